//! `xneck record`: more of an existing record, written beside it (`xneck-record`).

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// What to write from a record.
#[derive(Debug, Subcommand)]
pub enum RecordCmd {
    /// The record's ROS 2 bag, RUN_DIR/ros2/ (what a run writes itself; for records made before).
    Ros2(Ros2Args),
}

/// Options of `xneck record ros2`.
#[derive(Debug, Args)]
pub struct Ros2Args {
    /// A run directory (results/<run-id>): its joint_state.csv, reference.csv, tool_pose.csv.
    run_dir: PathBuf,
}

/// Runs an `xneck record` command.
pub fn run(cmd: RecordCmd) -> Result<()> {
    match cmd {
        RecordCmd::Ros2(a) => ros2(a),
    }
}

fn ros2(args: Ros2Args) -> Result<()> {
    let converted = xneck_record::ros2::convert::convert(&args.run_dir)
        .with_context(|| format!("writing the ROS 2 bag of {}", args.run_dir.display()))?;
    for file in converted.files {
        println!("{}", args.run_dir.join(file).display());
    }
    for (topic, n) in converted.messages {
        println!("  {topic}: {n} messages");
    }
    Ok(())
}
