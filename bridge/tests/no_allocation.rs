//! One cycle of the bridge loop allocates nothing: the counting global allocator of
//! `allocation_counter` sees zero allocations on this thread across many `BridgeLoop::cycle`
//! calls after a warm-up. A cycle takes the device's states from an in-memory `DeviceLink` and
//! publishes them as `JointState`, then takes the controller's command, guards it and sends it
//! to the device, or the watchdog's safe tensions; every branch (duplicates, reordering, stale,
//! future and out-of-order commands, non-finite and out-of-range tensions, the slew limit, the
//! host watchdog's trip and recovery) runs inside the counted region.
//!
//! Over in-memory ports the count is zero. Over the run's iceoryx2 ports (a unique run, removed
//! at the end), under every wait strategy, every allocation is an iceoryx2 loan: iceoryx2
//! 0.10's `Publisher::loan_uninit` puts each loaned sample's shared state in an `Rc`
//! (eclipse-iceoryx/iceoryx2#101, "Introduce `Rc` with custom allocator"), once per state
//! published (`Outlet::send`) and, with a waiter-flag strategy, once per announcement of the
//! reader's flag (`Inlet::receive_within` when no command is there yet).

mod common;

use common::{command, unique_run};
use std::cell::Cell;
use std::hint::black_box;
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{BridgeLoop, BridgePorts, BridgeReport, LoopPorts};
use xneck_bridge::config::{RangePolicy, UdpPlantConfig};
use xneck_bridge::link::{DeviceCommand, DeviceLink, DeviceState, LinkCounters, LinkError};
use xneck_bridge::protocol::{COMMAND_HOST_SAFE, STATE_SAFE_MODE, StatePayload};
use xneck_runtime::ipc::{Inlet, IpcError, Outlet, RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

/// Allocations on this thread while `f` runs, and what it returned; those of a call nested in
/// `f` count in both.
fn allocations_in<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let mut r = None;
    let n = allocation_counter::measure(|| r = Some(f())).count_total;
    (n as usize, r.expect("measure ran the closure"))
}

const JOINTS: usize = 2;
/// The device period (ms) and the host watchdog's limit (periods): a cycle that answers a state
/// would have to stall 50 ms for the watchdog to answer it instead.
const PERIOD_MS: f64 = 10.0;
const WATCHDOG_PERIODS: u32 = 5;
/// Tension range and slew limit of the guard (5 N per device period).
const F_MIN: f64 = 2.0;
const F_MAX: f64 = 60.0;
const SLEW_N_PER_S: f64 = 500.0;
const SAFE: [f64; 2] = [10.0, 10.0];

/// The device end of an in-memory link: the states it sent that the bridge has not read yet
/// (a fixed ring), and what it received. Allocates nothing.
#[derive(Debug, Default)]
struct MemoryLink {
    inbox: [Option<DeviceState>; 4],
    head: usize,
    tail: usize,
    last_command: Option<DeviceCommand>,
    hellos: u64,
    /// Commands whose tensions left the range or moved more than the slew limit allows.
    unguarded: u64,
    counters: LinkCounters,
}

impl MemoryLink {
    fn deliver(&mut self, s: DeviceState) {
        assert!(self.tail - self.head < self.inbox.len(), "inbox full");
        self.inbox[self.tail % self.inbox.len()] = Some(s);
        self.tail += 1;
    }

    /// The device has an answer (a forwarded command or the safe tensions) to state `seq`.
    fn answered(&self, seq: u64) -> bool {
        self.last_command.is_some_and(|c| c.command.state_seq == seq)
    }
}

impl DeviceLink for MemoryLink {
    fn send_command(&mut self, command: &DeviceCommand) -> Result<(), LinkError> {
        let f = command.command.tension_n;
        let from = self.last_command.map_or(f, |c| c.command.tension_n);
        let step = SLEW_N_PER_S * PERIOD_MS * 1e-3 + 1e-9;
        let guarded = (0..2).all(|i| (F_MIN..=F_MAX).contains(&f[i]) && (f[i] - from[i]).abs() <= step);
        self.unguarded += u64::from(!guarded);
        self.last_command = Some(*command);
        self.counters.packets_sent += 1;
        Ok(())
    }

    fn send_hello(&mut self, _joints: u8, _period_us: u32) -> Result<(), LinkError> {
        self.hellos += 1;
        self.counters.packets_sent += 1;
        Ok(())
    }

    fn poll_state(&mut self, timeout: Duration) -> Result<Option<DeviceState>, LinkError> {
        if self.head == self.tail {
            // Nothing sent: the wait a real link would spend on its socket.
            std::thread::sleep(timeout);
            return Ok(None);
        }
        let s = self.inbox[self.head % self.inbox.len()].take();
        self.head += 1;
        self.counters.packets_received += 1;
        Ok(s)
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}

/// What happens around the device's state k, by k's place in the pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Normal,
    /// No answer: the host watchdog answers (and trips on the first of a run).
    Silent,
    /// A non-finite answer, then a valid one.
    NonFinite,
    /// An out-of-range answer (clamped, or dropped and then a valid one).
    OutOfRange,
    /// A jump the slew limit holds back.
    Jump,
    /// An answer to the previous state, then a valid one.
    Stale,
    /// An answer to the next state, then a valid one.
    Future,
    /// An answer with the previous command's number, then a valid one.
    ReusedSeq,
    /// The previous state again before this one: its answer goes out again.
    Duplicate,
    /// The state before the previous one, then this one.
    Reordered,
    /// A state of the wrong joint count, then this one.
    WrongJoints,
    /// This state flagged as in the device's safe mode.
    DeviceSafe,
}

const KINDS: [Kind; 12] = [
    Kind::Normal,
    Kind::Silent,
    Kind::NonFinite,
    Kind::OutOfRange,
    Kind::Jump,
    Kind::Stale,
    Kind::Future,
    Kind::ReusedSeq,
    Kind::Duplicate,
    Kind::Reordered,
    Kind::WrongJoints,
    Kind::DeviceSafe,
];

/// States per pattern.
const PATTERN: u64 = 200;

fn kind(k: u64) -> Kind {
    match k % PATTERN {
        0 => Kind::Normal,
        150..153 => Kind::Silent,
        n if n % 37 == 0 => Kind::NonFinite,
        n if n % 23 == 0 => Kind::OutOfRange,
        n if n % 50 == 0 => Kind::Jump,
        n if n % 29 == 0 => Kind::Stale,
        n if n % 31 == 0 => Kind::Future,
        n if n % 19 == 0 => Kind::ReusedSeq,
        n if n % 41 == 0 => Kind::Duplicate,
        n if n % 43 == 0 => Kind::Reordered,
        n if n % 47 == 0 => Kind::WrongJoints,
        n if n % 53 == 0 => Kind::DeviceSafe,
        _ => Kind::Normal,
    }
}

fn device_state(seq: u64, joints: usize, flags: u32) -> DeviceState {
    let t = seq as f64 * 1e-3;
    let alpha = [0.1 * t.sin(), -0.05 * t.cos(), 0.0];
    let alpha_dot = [0.1 * t.cos(), 0.05 * t.sin(), 0.0];
    DeviceState {
        seq,
        device_time_ns: seq * 1_000_000,
        state: StatePayload::new(flags, &alpha[..joints], &alpha_dot[..joints], [20.0, 15.0]),
    }
}

/// The bridge's ports ([`LoopPorts`]) and the stand-in controller's end of them.
trait Harness: LoopPorts {
    /// The controller sends `command`.
    fn send_command(&self, command: TensionCommand);
    /// `seq` of the newest state the controller has seen.
    fn newest_state(&self) -> Option<u64>;
    /// States published so far, and the allocations inside those publishes.
    fn publishes(&self) -> (u64, usize);
}

/// In-memory ports: one command slot that the newest command replaces (as the run's command
/// inlet of one sample with safe overflow), and the newest state published.
#[derive(Debug, Default)]
struct MemoryPorts {
    command: Cell<Option<TensionCommand>>,
    newest: Cell<Option<u64>>,
    published: Cell<u64>,
}

impl LoopPorts for MemoryPorts {
    fn publish_state(&self, state: JointState) -> Result<(), IpcError> {
        self.newest.set(Some(state.seq));
        self.published.set(self.published.get() + 1);
        Ok(())
    }

    fn try_take_command(&self) -> Result<Option<TensionCommand>, IpcError> {
        Ok(self.command.take())
    }

    fn take_command_within(&self, timeout: Duration) -> Result<Option<TensionCommand>, IpcError> {
        let command = self.command.take();
        if command.is_none() {
            // No controller on another thread could answer meanwhile: the wait, and nothing.
            std::thread::sleep(timeout);
        }
        Ok(command)
    }
}

impl Harness for MemoryPorts {
    fn send_command(&self, command: TensionCommand) {
        self.command.set(Some(command));
    }

    fn newest_state(&self) -> Option<u64> {
        self.newest.get()
    }

    fn publishes(&self) -> (u64, usize) {
        (self.published.get(), 0)
    }
}

/// The run's iceoryx2 ports, the allocations inside their sends counted apart, and the
/// controller's ports on a node of its own.
struct Iceoryx2Ports {
    ports: BridgePorts,
    sends: Cell<u64>,
    send_allocations: Cell<usize>,
    states: Inlet<JointState>,
    commands: Outlet<TensionCommand>,
    newest: Cell<Option<u64>>,
    // Dropped after the ports.
    _nodes: [RunNode; 2],
}

impl Iceoryx2Ports {
    fn open(run: &RunServices, wait: WaitStrategy) -> Self {
        let plant = RunNode::new(run, "plant").unwrap();
        let ports = BridgePorts::open(&plant, run, wait).unwrap();
        let controller = RunNode::new(run, "controller").unwrap();
        let states = controller.inlet(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let commands = controller.outlet(&run.tension_command()).unwrap();
        assert!(ports.connected(true));
        Self {
            ports,
            sends: Cell::new(0),
            send_allocations: Cell::new(0),
            states,
            commands,
            newest: Cell::new(None),
            _nodes: [plant, controller],
        }
    }
}

impl LoopPorts for Iceoryx2Ports {
    fn publish_state(&self, state: JointState) -> Result<(), IpcError> {
        let (n, sent) = allocations_in(|| self.ports.publish_state(state));
        self.send_allocations.set(self.send_allocations.get() + n);
        self.sends.set(self.sends.get() + 1);
        sent
    }

    fn try_take_command(&self) -> Result<Option<TensionCommand>, IpcError> {
        self.ports.try_take_command()
    }

    fn take_command_within(&self, timeout: Duration) -> Result<Option<TensionCommand>, IpcError> {
        self.ports.take_command_within(timeout)
    }
}

impl Harness for Iceoryx2Ports {
    fn send_command(&self, command: TensionCommand) {
        self.commands.send(command).unwrap();
    }

    fn newest_state(&self) -> Option<u64> {
        while let Some(s) = self.states.try_receive().unwrap() {
            self.newest.set(Some(s.seq));
        }
        self.newest.get()
    }

    fn publishes(&self) -> (u64, usize) {
        (self.sends.get(), self.send_allocations.get())
    }
}

/// What the counted cycles did.
#[derive(Debug)]
struct Outcome {
    /// Per kind of cycle: (kind, cycles, allocations outside the ports' publishes, inside).
    per_kind: Vec<(Kind, usize, usize, usize)>,
    cycles: u64,
    /// States the counted cycles published.
    publishes: u64,
}

/// Drives the bridge loop over `ports` through `patterns` patterns after one of warm-up,
/// counting the allocations of its cycles only (the stand-in device and controller work
/// between them).
fn drive(ports: &impl Harness, out_of_range: RangePolicy, patterns: u64) -> Outcome {
    let config = UdpPlantConfig {
        joints: JOINTS,
        device_period_ms: PERIOD_MS,
        connect_timeout_ms: 60_000.0,
        idle_timeout_ms: 60_000.0,
        watchdog_periods: WATCHDOG_PERIODS,
        safe_tension_n: SAFE,
        f_min_n: F_MIN,
        f_max_n: F_MAX,
        out_of_range,
        slew_limit_n_per_s: Some(SLEW_N_PER_S),
        ..UdpPlantConfig::default()
    };
    let settings = config.settings().unwrap();
    let mut per_kind = KINDS.map(|k| (k, 0, 0, 0));
    let (mut cycles, mut publishes) = (0, 0);
    let mut link = MemoryLink::default();
    // The controller's next command number.
    let mut next_seq = 0;
    let mut bridge = BridgeLoop::new(&settings, &link);
    for k in 0..(patterns + 1) * PATTERN {
        let kind = kind(k);
        let t = k as f64 * 1e-3;
        let good = [20.0 + 5.0 * (7.0 * t).sin(), 15.0 + 3.0 * (3.0 * t).cos()];
        let flags = if kind == Kind::DeviceSafe { STATE_SAFE_MODE } else { 0 };
        match kind {
            Kind::Duplicate => link.deliver(device_state(k - 1, JOINTS, 0)),
            Kind::Reordered => link.deliver(device_state(k - 2, JOINTS, 0)),
            Kind::WrongJoints => link.deliver(device_state(k, JOINTS + 1, 0)),
            _ => {}
        }
        link.deliver(device_state(k, JOINTS, flags));
        let first = match kind {
            Kind::Silent => None,
            Kind::NonFinite => Some((k, [f64::NAN, 10.0])),
            Kind::OutOfRange => Some((k, [150.0, -5.0])),
            Kind::Jump => Some((k, [55.0, 2.0])),
            Kind::Stale => Some((k - 1, good)),
            Kind::Future => Some((k + 1, good)),
            _ => Some((k, good)),
        };
        if let Some((state_seq, f)) = first {
            // A reused number is the previous command's.
            let seq = if kind == Kind::ReusedSeq { next_seq - 1 } else { next_seq };
            ports.send_command(command(seq, state_seq, f));
            next_seq = seq + 1;
        }
        // The command ports hold one command (the newest): a dropped one is taken by the
        // cycle that publishes state k, before the valid one follows.
        let dropped = matches!(kind, Kind::NonFinite | Kind::Stale | Kind::Future | Kind::ReusedSeq)
            || (kind == Kind::OutOfRange && out_of_range == RangePolicy::Reject);
        // Cycles until the device has its answer to state k (the watchdog's, if silent).
        let give_up = Instant::now() + Duration::from_secs(10);
        let mut first_cycle = true;
        while first_cycle || !link.answered(k) {
            assert!(Instant::now() < give_up, "state {k} ({kind:?}) unanswered");
            let before = ports.publishes();
            let (n, flow) = allocations_in(|| bridge.cycle(&mut link, ports));
            assert!(flow.unwrap().is_continue());
            let after = ports.publishes();
            if k >= PATTERN {
                let counts = &mut per_kind[KINDS.iter().position(|&x| x == kind).unwrap()];
                let inside = after.1 - before.1;
                counts.1 += 1;
                (counts.2, counts.3) = (counts.2 + n - inside, counts.3 + inside);
                cycles += 1;
                publishes += after.0 - before.0;
            }
            if std::mem::take(&mut first_cycle) && dropped {
                assert!(!link.answered(k), "state {k} ({kind:?}): the command was not dropped");
                ports.send_command(command(next_seq, k, good));
                next_seq += 1;
            }
        }
        let safe = link.last_command.unwrap().command.flags & COMMAND_HOST_SAFE != 0;
        assert_eq!(safe, kind == Kind::Silent, "state {k} ({kind:?})");
        assert_eq!(ports.newest_state(), Some(k), "state {k} ({kind:?}) published");
    }
    let report = bridge.finish(&link);
    check(&report, &link, out_of_range, patterns, cycles);
    Outcome { per_kind: per_kind.to_vec(), cycles, publishes }
}

/// Every branch ran, in every pattern (the warm-up's included), and the guard held.
fn check(r: &BridgeReport, link: &MemoryLink, out_of_range: RangePolicy, patterns: u64, cycles: u64) {
    let all = patterns + 1;
    assert!(cycles >= patterns * PATTERN, "{cycles} cycles");
    assert_eq!(link.unguarded, 0, "a command left the range or the slew limit");
    assert_eq!(link.hellos, 1);
    assert_eq!(r.states_published, all * PATTERN, "{r:?}");
    assert_eq!(r.watchdog_trips, all, "{r:?}");
    assert_eq!(r.watchdog_recoveries, all, "{r:?}");
    assert_eq!(r.safe_commands_sent, 3 * all, "{r:?}");
    for (name, counted) in [
        ("states_duplicate", r.states_duplicate),
        ("commands_retransmitted", r.commands_retransmitted),
        ("states_out_of_order", r.states_out_of_order),
        ("states_wrong_joints", r.states_wrong_joints),
        ("states_device_safe_mode", r.states_device_safe_mode),
        ("commands_rejected_stale", r.commands_rejected_stale),
        ("commands_rejected_future", r.commands_rejected_future),
        ("commands_rejected_out_of_order", r.commands_rejected_out_of_order),
        ("commands_rejected_non_finite", r.commands_rejected_non_finite),
        ("commands_slew_limited", r.commands_slew_limited),
    ] {
        assert!(counted >= all, "{name} = {counted}: {r:?}");
    }
    match out_of_range {
        RangePolicy::Clamp => assert!(r.commands_clamped >= all, "{r:?}"),
        RangePolicy::Reject => assert!(r.commands_rejected_out_of_range >= all, "{r:?}"),
    }
}

/// The kinds of cycle that allocated outside the ports' publishes, and how often.
fn allocating(outcome: &Outcome) -> Vec<(Kind, usize)> {
    outcome.per_kind.iter().filter(|(_, _, n, _)| *n > 0).map(|&(k, _, n, _)| (k, n)).collect()
}

#[test]
fn bridge_cycle_allocates_nothing() {
    for policy in [RangePolicy::Clamp, RangePolicy::Reject] {
        let outcome = drive(&MemoryPorts::default(), policy, 5);
        let allocated = allocating(&outcome);
        assert!(
            allocated.is_empty(),
            "{policy:?}: allocations in {} cycles, per kind of cycle: {allocated:?}",
            outcome.cycles
        );
    }
}

/// Over the run's ports every allocation is an iceoryx2 loan: one per state published, and,
/// with a waiter-flag strategy, one per announcement of the reader's flag (spinning, then
/// waiting: at most two per wait) in the cycles that waited in vain for a command.
#[test]
fn bridge_cycle_over_iceoryx2_allocates_only_in_iceoryx2_loans() {
    let mut failures = Vec::new();
    for wait in WaitStrategy::ALL {
        let run = unique_run(&format!("alloc-{}", wait.name()));
        let outcome = drive(&Iceoryx2Ports::open(&run, wait), RangePolicy::Clamp, 2);
        assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
        let in_publishes: usize = outcome.per_kind.iter().map(|k| k.3).sum();
        let outside = allocating(&outcome);
        println!(
            "{}: {} cycles, {} states published: {in_publishes} allocations inside the publishes, \
             outside them per kind of cycle {outside:?}",
            wait.name(),
            outcome.cycles,
            outcome.publishes,
        );
        if in_publishes as u64 > outcome.publishes {
            failures.push(format!(
                "{}: {in_publishes} allocations in {} publishes",
                wait.name(),
                outcome.publishes
            ));
        }
        for &(kind, cycles, n, _) in &outcome.per_kind {
            let flag_loans = if kind == Kind::Silent && wait.uses_waiter_flag() { 2 * cycles } else { 0 };
            if n > flag_loans {
                failures.push(format!("{}: {kind:?}: {n} allocations outside the publishes", wait.name()));
            }
        }
    }
    assert!(failures.is_empty(), "bridge cycles over iceoryx2 allocated:\n{}", failures.join("\n"));
}

/// In-memory ports whose publish allocates (boxes the state), as a regression in a cycle would.
#[derive(Debug, Default)]
struct AllocatingPorts(MemoryPorts);

impl LoopPorts for AllocatingPorts {
    fn publish_state(&self, state: JointState) -> Result<(), IpcError> {
        self.0.publish_state(*black_box(Box::new(state)))
    }

    fn try_take_command(&self) -> Result<Option<TensionCommand>, IpcError> {
        self.0.try_take_command()
    }

    fn take_command_within(&self, timeout: Duration) -> Result<Option<TensionCommand>, IpcError> {
        self.0.take_command_within(timeout)
    }
}

impl Harness for AllocatingPorts {
    fn send_command(&self, command: TensionCommand) {
        self.0.send_command(command)
    }

    fn newest_state(&self) -> Option<u64> {
        self.0.newest_state()
    }

    fn publishes(&self) -> (u64, usize) {
        self.0.publishes()
    }
}

/// The counter does count: an allocation inside the counted region is seen, once per call,
/// and one in a cycle's publish shows up in the kind of cycle it happened in.
#[test]
fn the_counter_sees_allocations() {
    assert_eq!(allocations_in(|| drop(black_box(Box::new(7u64)))).0, 1);
    assert_eq!(allocations_in(|| black_box(format!("{}", black_box(12345)))).0, 1);
    assert_eq!(allocations_in(|| black_box(7u64)).0, 0);
    let outcome = drive(&AllocatingPorts::default(), RangePolicy::Clamp, 1);
    let allocated: usize = allocating(&outcome).iter().map(|(_, n)| n).sum();
    assert_eq!(allocated as u64, outcome.publishes, "{outcome:?}");
    assert_eq!(outcome.publishes, PATTERN);
}
