//! `swarm`: spawn a UAV-guided UGV swarm from a scenario, one OS process per vehicle,
//! and write its results. The same executable is the world and every vehicle process
//! (hidden subcommands `world` and `vehicle NAME`, started by the supervisor). The
//! command line lives in the `swarm-cli` crate, the logic in the crates it calls.

fn main() {
    std::process::exit(swarm_cli::main());
}
