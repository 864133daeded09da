//! `xneck-controller`: computed-torque control as a process (see [`xneck_controller::process_cli`]).

fn main() -> anyhow::Result<()> {
    xneck_controller::process_cli::main(clap::Parser::parse())
}
