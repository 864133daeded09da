//! The plant process loop over real shared memory, answered by a stand-in controller that holds
//! constant tensions: lockstep reproduces the in-process simulation bit for bit, real time
//! applies one command or counts one miss per tick however many answers arrive, the binary exits cleanly on SIGTERM and leaves no files.

use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_plant_node::arm::{self as process, PlantPorts, PlantReport};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, STATE_HELD_COMMAND, STATE_SAFE_MODE, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

const STEP_TENSIONS: [f64; 2] = [20.0, 10.0];
/// A second answer to the same state, told apart from the first by its tensions.
const SECOND_TENSIONS: [f64; 2] = [18.0, 12.0];
/// Between two answers to one state: long enough for the plant to take the first off its
/// one-sample buffer before the second replaces it, well inside the 1 ms period.
const ANSWER_GAP: Duration = Duration::from_micros(100);

fn unique_run(tag: &str) -> RunServices {
    RunServices::new(&format!("plant-{tag}-{}", std::process::id())).unwrap()
}

/// Command number `seq` answering `state` with [`STEP_TENSIONS`].
fn step_answer(seq: u64, state: &JointState) -> TensionCommand {
    TensionCommand {
        seq,
        state_seq: state.seq,
        state_stamp_ns: state.publish_stamp_ns,
        publish_stamp_ns: xneck_runtime::ipc::monotonic_ns(),
        tension_n: STEP_TENSIONS,
        q_rad: 0.0,
        q_d_rad: 0.0,
        flags: 0,
        reserved: 0,
    }
}

/// Answers every state with [`STEP_TENSIONS`] until `states` states were answered or none comes.
fn answer_states(run: &RunServices, states: u64) -> u64 {
    answer_states_with(run, states, &[STEP_TENSIONS])
}

/// Answers every state once per entry of `tensions`, in order and [`ANSWER_GAP`] apart, until
/// `states` states were answered or none comes.
fn answer_states_with(run: &RunServices, states: u64, tensions: &[[f64; 2]]) -> u64 {
    let node = RunNode::new(run, "stand-in-controller").unwrap();
    let inlet = node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
    let outlet = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
    let mut answered = 0;
    let mut sent = 0;
    while answered < states {
        let Some(state) = inlet.receive_within(Duration::from_secs(5)).unwrap() else { break };
        for (i, &tension_n) in tensions.iter().enumerate() {
            if i > 0 {
                std::thread::sleep(ANSWER_GAP);
            }
            outlet.send(TensionCommand { tension_n, ..step_answer(sent, &state) }).unwrap();
            sent += 1;
        }
        answered += 1;
    }
    answered
}

/// Collects every state the plant publishes up to state `last`, on a thread of its own with a
/// buffer deep enough for the whole run; returns once it is subscribed.
fn spawn_observer(run: &RunServices, last: u64) -> std::thread::JoinHandle<Vec<JointState>> {
    let run = run.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let observer = std::thread::spawn(move || {
        let node = RunNode::new(&run, "observer").unwrap();
        let inlet = node
            .polled_inlet::<JointState>(&run.joint_state(), last as usize + 1, Duration::from_micros(200))
            .unwrap();
        ready_tx.send(()).unwrap();
        let mut states = Vec::new();
        while let Some(state) = inlet.receive_within(Duration::from_secs(5)).unwrap() {
            states.push(state);
            if state.seq >= last {
                break;
            }
        }
        states
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("observer subscribed");
    observer
}

fn run_plant(run: &RunServices, config: &PlantConfig) -> PlantReport {
    let node = RunNode::new(run, "plant").unwrap();
    let ports = PlantPorts {
        states: node.outlet(&run.joint_state()).unwrap(),
        commands: node.inlet(&run.tension_command(), CONTROL_BUFFER, config.wait).unwrap(),
    };
    process::run::<2>(config, ArmParams::default(), &ports, || false).unwrap()
}

#[test]
fn lockstep_matches_the_in_process_simulation_bit_for_bit() {
    let run = unique_run("lockstep");
    let config = PlantConfig { duration_s: 0.5, ..PlantConfig::default() };
    let ticks = config.ticks();
    let answerer = {
        let run = run.clone();
        std::thread::spawn(move || answer_states(&run, ticks))
    };
    let report = run_plant(&run, &config);
    assert_eq!(answerer.join().unwrap(), ticks);
    assert_eq!(
        (report.states_published, report.commands_applied, report.commands_rejected),
        (ticks + 1, ticks, 0)
    );

    // The same experiment in one process: 10 RK4 steps per 1 ms command.
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let (mut plant, _) =
        ArmPlant::at_equilibrium(arm, &TendonVector::from(config.initial_tension_n)).unwrap();
    for _ in 0..ticks * config.steps_per_tick() as u64 {
        plant.step(&TendonVector::from(STEP_TENSIONS), config.step_s);
    }
    let expected: Vec<u64> = plant.state().alpha.iter().map(|a| a.to_bits()).collect();
    let got: Vec<u64> = report.final_alpha_rad.iter().map(|a| a.to_bits()).collect();
    assert_eq!(got, expected, "lockstep run differs from the in-process run");
    assert!(report.final_alpha_rad[0].abs() > 0.01, "the arm did not move");
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
}

#[test]
fn real_time_applies_one_command_per_tick_however_many_answers_arrive() {
    // Every state is answered twice: the plant admits both when they arrive within one tick (the
    // newest applies), yet each tick applies one command or counts one miss. The published states
    // are counted independently: a tick that held its command says so in the next state's flags.
    let run = unique_run("realtime");
    let config = PlantConfig { duration_s: 0.3, pacing: Pacing::RealTime, ..PlantConfig::default() };
    let ticks = config.ticks();
    let observer = spawn_observer(&run, ticks);
    let answerer = {
        let run = run.clone();
        std::thread::spawn(move || answer_states_with(&run, ticks, &[STEP_TENSIONS, SECOND_TENSIONS]))
    };
    let report = run_plant(&run, &config);
    answerer.join().unwrap();
    let states = observer.join().unwrap();
    let seqs: Vec<u64> = states.iter().map(|s| s.seq).collect();
    assert_eq!(seqs, (0..=ticks).collect::<Vec<_>>(), "the observer missed states");
    assert_eq!(report.states_published, ticks + 1);

    let mut held = 0;
    for pair in states.windows(2) {
        let (before, after) = (&pair[0], &pair[1]);
        if after.flags & STATE_HELD_COMMAND != 0 {
            held += 1;
            if after.flags & STATE_SAFE_MODE == 0 {
                assert_eq!(after.tension_n, before.tension_n, "state {}: not the held command", after.seq);
            }
        } else {
            assert!(
                [STEP_TENSIONS, SECOND_TENSIONS].contains(&after.tension_n),
                "state {}: applied {:?}, no answer's tensions",
                after.seq,
                after.tension_n
            );
        }
    }
    assert_eq!(report.deadline_misses, held, "{report:?}");
    assert_eq!(report.commands_applied, ticks - held, "{report:?}");
    assert!(report.commands_applied > 0);
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
}

#[test]
fn real_time_starts_when_the_first_answer_comes() {
    // The first answer comes 50 periods late (a controller still starting up): tick 0 waits for
    // it, so state 1 is computed with it, carries its arrival stamp and is not a miss.
    let run = unique_run("primed");
    let config = PlantConfig { duration_s: 0.1, pacing: Pacing::RealTime, ..PlantConfig::default() };
    let answerer = {
        let run = run.clone();
        std::thread::spawn(move || {
            let node = RunNode::new(&run, "slow-starter").unwrap();
            let inlet = node.inlet::<JointState>(&run.joint_state(), 16, WaitStrategy::Event).unwrap();
            let outlet = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
            let mut state_1 = None;
            while let Some(state) = inlet.receive_within(Duration::from_secs(5)).unwrap() {
                if state.seq == 0 {
                    std::thread::sleep(Duration::from_millis(50));
                }
                if state.seq == 1 {
                    state_1 = Some(state);
                }
                outlet.send(step_answer(state.seq, &state)).unwrap();
                if state_1.is_some() {
                    break;
                }
            }
            state_1
        })
    };
    let report = run_plant(&run, &config);
    let state_1 = answerer.join().unwrap().expect("state 1 was published");
    assert_eq!(state_1.flags & STATE_HELD_COMMAND, 0, "tick 1 missed its answer");
    assert_eq!(state_1.tension_n, STEP_TENSIONS, "state 1 was not computed with the first answer");
    assert!(state_1.answer_received_ns > 0, "no arrival stamp for the first answer");
    assert_eq!(report.states_published, config.ticks() + 1);
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
}

#[test]
fn binary_stops_on_sigterm_and_leaves_no_files() {
    let run = unique_run("binary");
    let config_path = std::env::temp_dir().join(format!("{}.toml", run.run_id()));
    std::fs::write(&config_path, "duration_s = 1000.0\nanswer_timeout_ms = 60000.0\n").unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_xneck-plant"))
        .args(["--run-id", run.run_id(), "--config", config_path.to_str().unwrap()])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // Answer a few states so the loop is really running, then ask it to stop.
    assert_eq!(answer_states(&run, 50), 50);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), nix::sys::signal::Signal::SIGTERM)
        .unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "plant exited with {}", output.status);
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(report["states_published"].as_u64().unwrap() >= 50);
    std::fs::remove_file(config_path).unwrap();
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
}

#[test]
fn bad_settings_name_the_field() {
    let bad = [
        (PlantConfig { rate_hz: 0.0, ..PlantConfig::default() }, "rate_hz"),
        (PlantConfig { rate_hz: 3000.0, ..PlantConfig::default() }, "whole number"),
        (PlantConfig { joints: 9, ..PlantConfig::default() }, "joints"),
        (PlantConfig { initial_tension_n: [f64::NAN, 1.0], ..PlantConfig::default() }, "initial_tension_n"),
        (PlantConfig { duration_s: -1.0, ..PlantConfig::default() }, "duration_s"),
    ];
    for (config, field) in bad {
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let e = toml::from_str::<PlantConfig>("rate = 5").unwrap_err().to_string();
    assert!(e.contains("unknown field"), "{e}");
}
