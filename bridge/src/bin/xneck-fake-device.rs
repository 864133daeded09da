//! `xneck-fake-device`: the simulated arm behind the UDP device protocol (see
//! [`xneck_bridge::fake_device_cli`]).

fn main() -> std::process::ExitCode {
    xneck_bridge::fake_device_cli::main(clap::Parser::parse())
}
