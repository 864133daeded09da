#![allow(unsafe_code)]
mod common;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run, monotonic_ns};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::CONTROL_BUFFER;
struct Counting;
thread_local! { static A: Cell<usize> = const { Cell::new(0) }; static TRAP: Cell<bool> = const { Cell::new(false) }; }
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = A.try_with(|c| c.set(c.get() + 1));
        if TRAP.with(|t| t.replace(false)) {
            eprintln!("ALLOC size {} bt:\n{}", layout.size(), std::backtrace::Backtrace::force_capture());
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}
#[global_allocator]
static G: Counting = Counting;
fn n<R>(f: impl FnOnce() -> R) -> usize {
    let b = A.with(Cell::get);
    f();
    A.with(Cell::get) - b
}
#[test]
fn scratch() {
    let run = common::unique_run("scratch");
    {
        let a = RunNode::new(&run, "a").unwrap();
        let b = RunNode::new(&run, "b").unwrap();
        let out = a.outlet::<JointState>(&run.joint_state()).unwrap();
        let inl = b.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let cout = b.outlet::<TensionCommand>(&run.tension_command()).unwrap();
        let cin =
            a.inlet::<TensionCommand>(&run.tension_command(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let s = JointState::new(1, 0.0, &[0.0, 0.0], &[0.0, 0.0], [1.0, 1.0]);
        for _ in 0..10 {
            out.send(s).unwrap();
            inl.try_receive().unwrap();
        }
        eprintln!("send: {}", n(|| out.send(s).unwrap()));
        eprintln!("try_receive: {}", n(|| inl.try_receive().unwrap()));
        eprintln!("try_receive empty: {}", n(|| inl.try_receive().unwrap()));
        eprintln!("monotonic: {}", n(|| monotonic_ns()));
        let c = TensionCommand {
            seq: 0,
            state_seq: 0,
            state_stamp_ns: 0,
            publish_stamp_ns: 0,
            tension_n: [1.0; 2],
            q_rad: 0.0,
            q_d_rad: 0.0,
            flags: 0,
            reserved: 0,
        };
        cout.send(c).unwrap();
        eprintln!("receive_within ready: {}", n(|| cin.receive_within(Duration::from_millis(1)).unwrap()));
        eprintln!("receive_within empty: {}", n(|| cin.receive_within(Duration::from_millis(1)).unwrap()));
        TRAP.with(|t| t.set(true));
        out.send(s).unwrap();
        TRAP.with(|t| t.set(false));
    }
    finish_run(&run);
}
