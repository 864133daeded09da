//! `xneck-controller`: computed-torque control as a process (see [`xneck_controller_node::cli`]).

fn main() -> std::process::ExitCode {
    xneck_controller_node::cli::main(clap::Parser::parse())
}
