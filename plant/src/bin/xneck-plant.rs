//! `xneck-plant`: the simulated n-X arm as a process (see [`xneck_plant::process_cli`]).

fn main() -> std::process::ExitCode {
    xneck_plant::process_cli::main(clap::Parser::parse())
}
