//! The goto-slot vehicle executable: the whole `main` of a user's vehicle.

fn main() {
    std::process::exit(swarm_supervisor::child::controller_main(goto_slot::build));
}
