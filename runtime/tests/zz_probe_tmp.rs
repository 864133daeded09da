use xneck_runtime::ipc::*;
use xneck_runtime::messages::JointState;
use xneck_runtime::services::RunServices;
#[test]
fn probe() {
    let root = ipc_root();
    let max = max_run_id_len();
    eprintln!("root {root:?} max {max}");
    let id = "x".repeat(max);
    let run = RunServices::new(&id).unwrap();
    eprintln!("R+P = {}", root.to_string_lossy().len() + file_prefix(&run).len());
    for round in 0..400 {
        let node = RunNode::new(&run, "p").unwrap();
        let _o = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let r = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::Event);
        if let Err(e) = r {
            panic!("round {round}: {e}");
        }
    }
    let long = RunServices::new(&"y".repeat(max + 1)).unwrap();
    eprintln!("{}", RunNode::new(&long, "p").unwrap_err());
    eprintln!("{:?}", finish_run(&run));
}
