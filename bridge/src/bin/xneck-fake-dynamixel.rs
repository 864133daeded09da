//! `xneck-fake-dynamixel`: XM430-W350 servos and sensor boards on a pseudo-terminal, the
//! simulated arm behind them (see [`xneck_bridge::dynamixel::fake_cli`]).

fn main() -> std::process::ExitCode {
    xneck_bridge::dynamixel::fake_cli::main(clap::Parser::parse())
}
