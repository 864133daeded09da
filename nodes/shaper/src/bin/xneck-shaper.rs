//! `xneck-shaper`: publishes the reference of the controlled output for one run (see
//! [`xneck_shaper_node::cli`]).

fn main() -> std::process::ExitCode {
    xneck_shaper_node::cli::main(clap::Parser::parse())
}
