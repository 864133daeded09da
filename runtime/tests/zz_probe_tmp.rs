use xneck_runtime::ipc::WaitStrategy;
use xneck_runtime::ipc::{RunNode, finish_run};
use xneck_runtime::messages::JointState;
use xneck_runtime::services::RunServices;
#[test]
fn probe() {
    let run = RunServices::new("probe-run").unwrap();
    {
        let node = RunNode::new(&run, "p").unwrap();
        let _o = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let _i = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::Event).unwrap();
        std::process::Command::new("sh")
            .arg("-c")
            .arg("find /tmp/iceoryx2 /dev/shm -exec ls -ld {} + >&2")
            .status()
            .unwrap();
    }
    eprintln!("{:?}", finish_run(&run));
}
