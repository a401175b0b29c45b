//! The goto-slot vehicle executable: the whole `main` of a user's vehicle.

fn main() {
    std::process::exit(swarm_vehicle::controller_main(goto_slot::build));
}
