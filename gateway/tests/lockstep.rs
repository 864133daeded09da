//! A lockstep loop split over two "hosts" on this machine: the plant process's loop in iceoryx2
//! domain A, a controller in domain B, the gateways between them over loopback TCP. The plant's
//! final state equals the in-process simulation of the same loop bit for bit: every state and
//! every command crossed unchanged, none lost, none applied twice.

use std::net::TcpListener;
use std::time::{Duration, Instant};
use xneck_common::{ArmParams, TendonArm, TendonVector};
use xneck_gateway::{GatewayConfig, GatewayReport, Stream};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::PlantConfig;
use xneck_plant_node::arm::{self as process, PlantPorts};
use xneck_runtime::ipc::{RunNode, StopFlag, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::CONTROL_BUFFER;

/// Every wait of this test gives up after this long.
const PATIENCE: Duration = Duration::from_secs(10);

/// The controller's law: tensions from the state (so a changed bit in a state or a command, or a
/// lost or repeated one, changes the trajectory).
fn law(alpha: &[f64], alpha_dot: &[f64]) -> [f64; 2] {
    [20.0 + 4.0 * alpha[0] - 0.3 * alpha_dot[0], 10.0 - 2.0 * alpha[1] + 0.2 * alpha_dot[1]]
}

#[test]
fn lockstep_across_the_gateways_equals_the_in_process_run_bit_for_bit() {
    let run_id = format!("gw-lockstep-{}", std::process::id());
    let endpoint = {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
    };
    let plant_host = GatewayConfig {
        run_id: run_id.clone(),
        ipc_domain: Some("plant-host".into()),
        export: vec![Stream::JointState],
        import: vec![Stream::TensionCommand],
        listen: vec![endpoint.clone()],
        // A lockstep loop waits for every answer: the loop streams block rather than drop, as
        // the launcher sets for lockstep runs (hosts.rs). With the real-time default a sample
        // dropped on a busy machine would stall the plant until its answer time-out.
        lossless_loop: true,
        ..GatewayConfig::default()
    };
    let controller_host = GatewayConfig {
        ipc_domain: Some("controller-host".into()),
        export: vec![Stream::TensionCommand],
        import: vec![Stream::JointState],
        listen: vec![],
        connect: vec![endpoint],
        ..plant_host.clone()
    };
    let (run_a, run_b) = (plant_host.validate().unwrap(), controller_host.validate().unwrap());
    let config = PlantConfig { duration_s: 0.3, ..PlantConfig::default() };
    let ticks = config.ticks();

    // The controller subscribes before anything crosses (under `xneck run` the handshake sees
    // to that: the plant starts only once every process reported ready).
    let controller = {
        let run = run_b.clone();
        let (subscribed_tx, subscribed) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let node = RunNode::new(&run, "controller").unwrap();
            let states =
                node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
            let commands = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
            subscribed_tx.send(()).unwrap();
            let mut answered = 0;
            while answered < ticks {
                let Some(state) = states.receive_within(PATIENCE).unwrap() else { break };
                let n = state.joints as usize;
                commands
                    .send(TensionCommand {
                        seq: answered,
                        state_seq: state.seq,
                        state_stamp_ns: state.publish_stamp_ns,
                        publish_stamp_ns: 0,
                        tension_n: law(&state.alpha_rad[..n], &state.alpha_dot_rad_s[..n]),
                        q_rad: 0.0,
                        q_d_rad: 0.0,
                        flags: 0,
                        reserved: 0,
                    })
                    .unwrap();
                answered += 1;
            }
            answered
        });
        subscribed.recv_timeout(PATIENCE).unwrap();
        thread
    };
    let gateway = |config: GatewayConfig, stop: &StopFlag| {
        let (run, stop) = (config.validate().unwrap(), stop.clone());
        std::thread::spawn(move || xneck_gateway::run(&config, &run, &stop).unwrap())
    };
    let stop = StopFlag::never();
    let gateways = [gateway(plant_host, &stop), gateway(controller_host, &stop)];

    let report = {
        let node = RunNode::new(&run_a, "plant").unwrap();
        let ports = PlantPorts {
            states: node.outlet(&run_a.joint_state()).unwrap(),
            commands: node.inlet(&run_a.tension_command(), CONTROL_BUFFER, config.wait).unwrap(),
        };
        process::run::<2>(&config, ArmParams::default(), &ports, || false)
    };
    stop.set();
    let give_up = Instant::now() + PATIENCE;
    while gateways.iter().any(|g| !g.is_finished()) && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(10));
    }
    let [a, b]: [GatewayReport; 2] = gateways.map(|g| g.join().unwrap());
    // On a failed loop, what each gateway forwarded says where a sample stopped.
    let report = report.unwrap_or_else(|e| {
        panic!("the plant's loop failed: {e}\nplant host: {a:?}\ncontroller host: {b:?}")
    });
    assert_eq!(controller.join().unwrap(), ticks);
    assert_eq!(
        (report.states_published, report.commands_applied, report.commands_rejected),
        (ticks + 1, ticks, 0)
    );
    let forwarded = |r: &GatewayReport, s: Stream| r.stream(s).map(|s| (s.forwarded, s.dropped.total()));
    assert_eq!(forwarded(&a, Stream::JointState), Some((ticks + 1, 0)));
    assert_eq!(forwarded(&b, Stream::TensionCommand), Some((ticks, 0)));
    assert_eq!(forwarded(&a, Stream::TensionCommand), Some((ticks, 0)));

    // The same loop in one process: the law answers each state, 1 ms of RK4 steps with it held.
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let (mut plant, _) =
        ArmPlant::at_equilibrium(arm, &TendonVector::from(config.initial_tension_n)).unwrap();
    for _ in 0..ticks {
        let s = plant.state();
        let f = TendonVector::from(law(s.alpha.as_slice(), s.alpha_dot.as_slice()));
        for _ in 0..config.steps_per_tick() {
            plant.step(&f, config.step_s);
        }
    }
    let expected: Vec<u64> = plant.state().alpha.iter().map(|a| a.to_bits()).collect();
    let got: Vec<u64> = report.final_alpha_rad.iter().map(|a| a.to_bits()).collect();
    assert_eq!(got, expected, "the split run differs from the in-process run");
    assert!(report.final_alpha_rad[0].abs() > 1e-3, "the arm did not move: {:?}", report.final_alpha_rad);
    assert_eq!(finish_run(&run_a), Vec::<std::path::PathBuf>::new());
    assert_eq!(finish_run(&run_b), Vec::<std::path::PathBuf>::new());
}
