//! `xneck-bridge-dynamixel`: a Dynamixel Protocol 2.0 bus as the run's plant (see
//! [`xneck_bridge::dynamixel::process_cli`]).

fn main() -> std::process::ExitCode {
    xneck_bridge::dynamixel::process_cli::main(clap::Parser::parse())
}
