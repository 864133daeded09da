//! `xneck-shaper`: publishes the reference of the controlled output for one run (see
//! [`xneck_shaper::process_cli`]).

fn main() -> std::process::ExitCode {
    xneck_shaper::process_cli::main(clap::Parser::parse())
}
