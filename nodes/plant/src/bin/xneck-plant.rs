//! `xneck-plant`: the simulated n-X arm as a process (see [`xneck_plant_node::cli`]).

fn main() -> std::process::ExitCode {
    xneck_plant_node::cli::main(clap::Parser::parse())
}
