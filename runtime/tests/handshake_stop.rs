//! A supervised process's handshake ends on SIGINT/SIGTERM, in both of its waits: for its
//! partners' ports and, after Ready, for the launcher's Start. The time-outs are an hour, so
//! only the stop flag can end them. One test in this binary: the signal is process-wide.

mod common;

use common::supervised as args;
use std::sync::mpsc;
use std::time::Duration;
use xneck_runtime::control::{Conductor, Handshake};
use xneck_runtime::ipc::finish_run;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::ProcessContext;

fn sigterm_after(wait: Duration) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        std::thread::sleep(wait);
        nix::sys::signal::kill(nix::unistd::Pid::this(), nix::sys::signal::Signal::SIGTERM).unwrap();
    })
}

#[test]
fn sigterm_ends_both_waits_of_a_supervised_handshake() {
    // Waiting for partners that never come.
    let run_id = format!("hs-ports-{}", std::process::id());
    let mut context = ProcessContext::new(&args(&run_id), ProcessRole::Shaper).unwrap();
    let signal = sigterm_after(Duration::from_millis(50));
    assert_eq!(context.begin(|| false).unwrap(), Handshake::Stopped);
    signal.join().unwrap();
    let services = context.services.clone();
    drop(context);
    assert!(finish_run(&services).is_empty());

    // Ready sent (the launcher saw it), waiting for a Start that never comes.
    let run_id = format!("hs-start-{}", std::process::id());
    let args = args(&run_id);
    let (created, conductor_ready) = mpsc::channel();
    let launcher = std::thread::spawn(move || {
        let services = xneck_runtime::services::RunServices::new(&run_id).unwrap();
        let mut conductor = Conductor::new(&services).unwrap();
        created.send(()).unwrap();
        conductor.wait_ready(&[ProcessRole::Plant], Duration::from_secs(3600), || false).unwrap();
        nix::sys::signal::kill(nix::unistd::Pid::this(), nix::sys::signal::Signal::SIGTERM).unwrap();
    });
    conductor_ready.recv().unwrap();
    let mut context = ProcessContext::new(&args, ProcessRole::Plant).unwrap();
    assert_eq!(context.begin(|| true).unwrap(), Handshake::Stopped);
    launcher.join().unwrap();
    let services = context.services.clone();
    drop(context);
    assert!(finish_run(&services).is_empty());
}
