//! The controller's process loop over real shared memory: it answers each state once, with the
//! reference of that state's sequence number, and drops (and counts) what it must not answer.

use std::time::Duration;
use xneck_common::{ArmParams, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_controller_node::control::{ControllerPorts, run};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, Reference, TensionCommand};
use xneck_runtime::services::{REFERENCE_BUFFER, RunServices};

fn state(seq: u64, alpha: [f64; 2]) -> JointState {
    JointState::new(seq, seq as f64 * 1e-3, &alpha, &[0.0, 0.0], [10.0, 10.0])
}

#[test]
fn repeated_old_and_invalid_states_are_dropped_and_counted() {
    let services = RunServices::new(&format!("ctl-proc-{}", std::process::id())).unwrap();
    let node = RunNode::new(&services, "harness").unwrap();
    // Deep buffers: this test sends ahead instead of waiting for each answer.
    let ports = ControllerPorts {
        states: node.inlet(&services.joint_state(), 16, WaitStrategy::Event).unwrap(),
        references: node.inlet(&services.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap(),
        commands: node.outlet(&services.tension_command()).unwrap(),
    };
    let commands =
        node.inlet::<TensionCommand>(&services.tension_command(), 16, WaitStrategy::Event).unwrap();
    let (states, references) = (
        node.outlet::<JointState>(&services.joint_state()).unwrap(),
        node.outlet::<Reference>(&services.reference()).unwrap(),
    );
    for seq in 0..8 {
        let q_d = 0.1 + seq as f64 * 1e-3;
        let r = Reference {
            seq,
            time_s: 0.0,
            publish_stamp_ns: 0,
            q_d,
            q_d_dot: 0.0,
            q_d_dd: 0.0,
            y_d: q_d,
            flags: 0,
            reserved: 0,
        };
        references.send(r).unwrap();
    }
    let at_rest = [0.2, 0.18];
    for s in [
        state(0, at_rest),
        state(1, at_rest),
        state(1, at_rest),
        state(0, at_rest),
        state(2, [f64::NAN, 0.0]),
        state(2, at_rest),
    ] {
        states.send(s).unwrap();
    }
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let mut ctc = ComputedTorque::new(arm, &ControllerConfig::default()).unwrap();
    let report =
        run(&mut ctc, Duration::from_millis(500), &ports, Duration::from_millis(300), || false).unwrap();
    assert_eq!(
        (report.commands_sent, report.states_out_of_order, report.states_rejected),
        (3, 2, 1),
        "{report:?}"
    );
    assert_eq!(report.reference_misses, 0);
    let answered: Vec<(u64, f64)> =
        std::iter::from_fn(|| commands.try_receive().unwrap()).map(|c| (c.state_seq, c.q_d_rad)).collect();
    assert_eq!(answered, vec![(0, 0.1), (1, 0.1 + 1e-3), (2, 0.1 + 2e-3)]);
    drop((ports, commands, states, references, node));
    assert!(finish_run(&services).is_empty());
}
