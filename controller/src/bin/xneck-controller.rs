//! `xneck-controller`: computed-torque control as a process (see [`xneck_controller::process_cli`]).

fn main() -> std::process::ExitCode {
    xneck_controller::process_cli::main(clap::Parser::parse())
}
