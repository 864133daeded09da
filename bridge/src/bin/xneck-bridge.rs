//! `xneck-bridge`: a device on UDP as the run's plant (see [`xneck_bridge::process_cli`]).

fn main() -> std::process::ExitCode {
    xneck_bridge::process_cli::main(clap::Parser::parse())
}
