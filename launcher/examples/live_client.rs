//! A headless Foxglove client for `xneck run --live`: subscribes to every live channel, reads
//! until the run ends, and prints each channel's message count, fields and last message. With
//! `--live-wait-client` the run starts when it has subscribed: the way to measure what a
//! connected client costs the loop (docs/recording.md, "Live view").
//!
//! `cargo run --release --example live_client -- [ws://127.0.0.1:8765]`

#[path = "../tests/support/foxglove_client.rs"]
mod foxglove_client;

use std::time::Duration;

fn main() -> Result<(), foxglove_client::Error> {
    let url = std::env::args().nth(1).unwrap_or_else(|| "ws://127.0.0.1:8765".into());
    // A run's processes start within seconds of the subscription; a read waiting longer means
    // the launcher is gone.
    let channels = foxglove_client::watch(&url, Duration::from_secs(600))?;
    for channel in channels.values() {
        let fields: Vec<&str> = channel.schema["properties"]
            .as_object()
            .map_or_else(Vec::new, |p| p.keys().map(String::as_str).collect());
        let last = channel.messages.last().map_or_else(String::new, |(_, m)| m.to_string());
        println!(
            "{:<22} {:>7} messages  fields {}",
            channel.topic,
            channel.messages.len(),
            fields.join(", ")
        );
        println!("{:<22} last {last}", "");
    }
    Ok(())
}
