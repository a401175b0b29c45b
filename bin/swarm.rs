//! `swarm`: spawn a UAV-guided UGV swarm from a scenario, one OS process per vehicle,
//! and write its results. The same executable is the world and every vehicle process
//! (hidden subcommands `world` and `vehicle NAME`, started by the supervisor). The
//! command line and all logic live in the `swarm-supervisor` crate.

fn main() {
    std::process::exit(swarm_supervisor::cli::main());
}
