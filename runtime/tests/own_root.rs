//! Each user's runs under an iceoryx2 root of their own: where a run's files go (the root of
//! `XNECK_IPC_ROOT`, or `/tmp/xneck-<uid>/`), that no file of a run is open to other users, that
//! another user's run of the same id neither blocks nor sees this one, and what a set-up failure
//! says.

mod common;

use common::{TempRoot, files_of_this_root, part, run_part, stem, tagged};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::Duration;
use xneck_runtime::ipc::{
    IPC_ROOT_ENV, MAX_ROOT_AND_PREFIX_LEN, RunNode, WaitStrategy, clean_stale_runs, file_prefix, finish_run,
    ipc_root, leftover_files, max_run_id_len,
};
use xneck_runtime::messages::JointState;
use xneck_runtime::services::RunServices;

fn uid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

fn mode(path: &Path) -> u32 {
    std::fs::symlink_metadata(path).unwrap().mode() & 0o7777
}

/// Directories under `root`, itself included.
fn dirs_under(root: &Path) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            if entry.file_type().unwrap().is_dir() {
                stack.push(entry.path());
            }
        }
        dirs.push(dir);
    }
    dirs
}

#[test]
fn without_the_variable_the_root_is_the_users_own() {
    if std::env::var_os(IPC_ROOT_ENV).is_some() {
        eprintln!("{IPC_ROOT_ENV} is set: the default root is not in use here");
        return;
    }
    assert_eq!(ipc_root(), PathBuf::from(format!("/tmp/xneck-{}/", uid())));
    let run = RunServices::new("r-1").unwrap().in_domain(Some("d")).unwrap();
    assert_eq!(file_prefix(&run), format!("xneck{}_r-1.d_", uid()));
}

#[test]
fn a_run_lives_under_the_root_of_its_environment_with_the_user_and_root_in_its_file_names() {
    const TEST: &str =
        "a_run_lives_under_the_root_of_its_environment_with_the_user_and_root_in_its_file_names";
    if part().is_some() {
        let root = PathBuf::from(std::env::var(IPC_ROOT_ENV).unwrap());
        assert_eq!(ipc_root(), PathBuf::from(format!("{}/", root.display())));
        let run = RunServices::new(&format!("own-{}", std::process::id())).unwrap();
        let prefix = file_prefix(&run);
        // The user, and a tag of the root: the /dev/shm files of two roots never meet.
        assert!(prefix.starts_with(&format!("xneck{}-", uid())), "{prefix}");
        assert!(prefix.ends_with(&format!("_{}_", run.run_id())), "{prefix}");
        {
            let node = RunNode::new(&run, "own").unwrap();
            let _states = node.outlet::<JointState>(&run.joint_state()).unwrap();
            let _reader = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::Event).unwrap();
            let files = leftover_files(&run);
            let (in_shm, in_root): (Vec<_>, Vec<_>) = files.iter().partition(|p| p.starts_with("/dev/shm"));
            assert!(!in_shm.is_empty() && !in_root.is_empty(), "{files:?}");
            assert!(in_root.iter().all(|p| p.starts_with(&root)), "{files:?}");
            assert!(root.join("nodes").is_dir() && root.join("services").is_dir());
        }
        assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
        assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
        common::say("stem", &stem());
        return;
    }
    // Two roots: the same run id in both, and the default root, give three stems.
    let (a, b) = (TempRoot::new("own-a"), TempRoot::new("own-b"));
    let stem_a = tagged(&run_part(TEST, "run", &a.0, &[]), "stem").concat();
    let stem_b = tagged(&run_part(TEST, "run", &b.0, &[]), "stem").concat();
    assert!(!stem_a.is_empty() && stem_a != stem_b, "{stem_a} {stem_b}");
    assert_ne!(stem_a, format!("xneck{}_", uid()));
    // A trailing slash names the same root.
    let again =
        tagged(&run_part(TEST, "run", &PathBuf::from(format!("{}/", a.0.display())), &[]), "stem").concat();
    assert_eq!(again, stem_a);
}

#[test]
fn no_file_of_a_run_is_open_to_other_users() {
    const TEST: &str = "no_file_of_a_run_is_open_to_other_users";
    if part().is_some() {
        let run = RunServices::new(&format!("private-{}", std::process::id())).unwrap();
        {
            let node = RunNode::new(&run, "private").unwrap();
            let _states = node.outlet::<JointState>(&run.joint_state()).unwrap();
            let _flagged = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::WaiterFlag).unwrap();
            let _polled =
                node.polled_inlet::<JointState>(&run.joint_state(), 1, Duration::from_millis(1)).unwrap();
            let files = leftover_files(&run);
            // iceoryx2 creates the node counter segment with 0666: it must be among the files.
            assert!(files.iter().any(|p| p.to_string_lossy().ends_with(".global_mgmt")), "{files:?}");
            let open: Vec<String> = files
                .iter()
                .map(|p| (p, mode(p)))
                .filter(|(_, m)| m & 0o077 != 0)
                .map(|(p, m)| format!("{} {m:o}", p.display()))
                .collect();
            assert_eq!(open, Vec::<String>::new(), "files others may open");
            let dirs: Vec<String> = dirs_under(&ipc_root())
                .iter()
                .filter(|d| mode(d) & 0o077 != 0)
                .map(|d| format!("{} {:o}", d.display(), mode(d)))
                .collect();
            assert_eq!(dirs, Vec::<String>::new(), "directories others may enter");
            assert_eq!(mode(&ipc_root()), 0o700);
        }
        assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
        assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
        return;
    }
    let root = TempRoot::new("private");
    // A root that exists open to everyone is closed to 0700 first.
    std::fs::set_permissions(&root.0, std::fs::Permissions::from_mode(0o777)).unwrap();
    run_part(TEST, "run", &root.0, &[]);
}

/// As root only (as in CI): a second user, `nobody`, runs the same run id under its own default
/// root while this user's run is alive. Where every user shared `/tmp/iceoryx2/` (created 0750 by
/// whoever came first), the second user's node could not even be created.
#[test]
fn another_users_run_of_the_same_id_neither_blocks_nor_sees_this_one() {
    const TEST: &str = "another_users_run_of_the_same_id_neither_blocks_nor_sees_this_one";
    const NOBODY: u32 = 65534;
    const RUN_ID: &str = "XNECK_TEST_RUN_ID";
    match part().as_deref() {
        Some("this") => {
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            {
                let node = RunNode::new(&run, "this").unwrap();
                let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
                let mut before = leftover_files(&run);
                before.sort();
                common::say("this", "ready");
                // Alive until the test closes stdin (after the other user's run).
                std::io::Read::read_to_end(&mut std::io::stdin(), &mut Vec::new()).unwrap();
                // It neither saw the other run nor lost a file to it.
                assert_eq!(states.readers(), 0);
                let mut now = leftover_files(&run);
                now.sort();
                assert_eq!(now, before);
            }
            assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            common::say("this", "passed");
        }
        Some("nobody") => {
            assert_eq!(uid(), NOBODY);
            assert_eq!(ipc_root(), PathBuf::from(format!("/tmp/xneck-{NOBODY}/")));
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            {
                let node = RunNode::new(&run, "nobody").unwrap();
                let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
                let _reader = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::Event).unwrap();
                // Its own files only, and its own reader only.
                let files = leftover_files(&run);
                let not_its = |p: &&PathBuf| {
                    !(p.starts_with(ipc_root())
                        || p.file_name().unwrap().to_string_lossy().starts_with(&format!("xneck{NOBODY}_")))
                };
                assert_eq!(files.iter().filter(not_its).count(), 0, "{files:?}");
                assert_eq!(states.readers(), 1);
                // The other user's live run is nothing it could clean.
                assert_eq!(clean_stale_runs(Duration::ZERO), Vec::<String>::new());
            }
            assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            common::say("nobody", "passed");
        }
        Some(_) => unreachable!(),
        None => {
            if uid() != 0 {
                eprintln!("not root: cannot start a process of another user; skipped");
                return;
            }
            use std::io::BufRead;
            use std::os::unix::process::CommandExt;
            let nobody_root = PathBuf::from(format!("/tmp/xneck-{NOBODY}"));
            let existed = nobody_root.exists();
            let root = TempRoot::new("users");
            let run_id = format!("users-{}", std::process::id());
            let mut this = common::child(TEST, "this");
            this.env(IPC_ROOT_ENV, &root.0).env(RUN_ID, &run_id).stdin(std::process::Stdio::piped());
            let mut this = this.spawn().unwrap();
            let mut lines =
                std::io::BufReader::new(this.stdout.take().unwrap()).lines().map_while(Result::ok);
            assert!(lines.any(|l| l == "this ready"), "this user's run did not start");
            let mut nobody = common::child(TEST, "nobody");
            nobody.env_remove(IPC_ROOT_ENV).env(RUN_ID, &run_id).uid(NOBODY).gid(NOBODY).current_dir("/");
            let output = nobody.output().unwrap();
            if !existed {
                let _ = std::fs::remove_dir_all(&nobody_root);
            }
            drop(this.stdin.take());
            let rest: Vec<String> = lines.collect();
            let status = this.wait().unwrap();
            assert_eq!(tagged(&common::passed(output, "nobody"), "nobody"), ["passed"]);
            assert!(status.success() && rest.iter().any(|l| l == "this passed"), "{status}: {rest:?}");
        }
    }
}

#[test]
fn a_set_up_failure_names_the_root_and_what_to_check() {
    const TEST: &str = "a_set_up_failure_names_the_root_and_what_to_check";
    match part().as_deref() {
        Some("blocked") => {
            let root = ipc_root();
            let run = RunServices::new(&format!("blocked-{}", std::process::id())).unwrap();
            // Something that is not iceoryx2's where its node directory goes.
            std::fs::write(root.join("nodes"), b"in the way").unwrap();
            let e = RunNode::new(&run, "plant").unwrap_err().to_string();
            assert!(e.starts_with("iceoryx2 set-up of 'plant': "), "{e}");
            assert!(e.contains(&format!("under {}", root.display())), "{e}");
            assert!(e.contains(&file_prefix(&run)), "{e}");
            assert!(e.contains("check that this directory is yours and writable"), "{e}");
            assert!(e.contains("`xneck run`") && e.contains(IPC_ROOT_ENV), "{e}");
            assert_eq!(e.lines().count(), 1, "one message: {e}");
            std::fs::remove_file(root.join("nodes")).unwrap();
            // Out of the way: the same run sets up.
            drop(RunNode::new(&run, "plant").unwrap());
            assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
            // A run id too long for this root is refused with the length that fits.
            let longest = max_run_id_len();
            assert_eq!(longest + root.to_string_lossy().len() + stem().len() + 1, MAX_ROOT_AND_PREFIX_LEN);
            let long = RunServices::new(&"l".repeat(longest + 1)).unwrap();
            let e = RunNode::new(&long, "plant").unwrap_err().to_string();
            assert!(e.contains(&format!("at most {longest} characters")), "{e}");
            assert!(leftover_files(&long).is_empty(), "a refused run created files");
            // The longest one works, event sockets included.
            let fits = RunServices::new(&"f".repeat(longest)).unwrap();
            {
                let node = RunNode::new(&fits, "plant").unwrap();
                let _states = node.outlet::<JointState>(&fits.joint_state()).unwrap();
                let _reader = node.inlet::<JointState>(&fits.joint_state(), 1, WaitStrategy::Event).unwrap();
            }
            assert_eq!(finish_run(&fits), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
        }
        Some("link") => {
            let run = RunServices::new("link").unwrap();
            let e = RunNode::new(&run, "plant").unwrap_err().to_string();
            assert!(
                e.contains("is a symbolic link") && e.contains("check that this directory is yours"),
                "{e}"
            );
        }
        Some("other-owner") => {
            let run = RunServices::new("owner").unwrap();
            let e = RunNode::new(&run, "plant").unwrap_err().to_string();
            assert!(e.contains("belongs to uid 65534, not to this user (uid 0)"), "{e}");
            assert!(e.contains("check that this directory is yours"), "{e}");
        }
        Some(_) => unreachable!(),
        None => {
            let root = TempRoot::new("blocked");
            run_part(TEST, "blocked", &root.0, &[]);
            // A link where the root should be: refused, and nothing created behind it.
            let target = TempRoot::new("target");
            let link = root.0.join("link");
            std::os::unix::fs::symlink(&target.0, &link).unwrap();
            run_part(TEST, "link", &link, &[]);
            assert_eq!(std::fs::read_dir(&target.0).unwrap().count(), 0);
            if uid() == 0 {
                // Another user's directory (as root, any owner can be made).
                let theirs = root.0.join("theirs");
                std::fs::create_dir(&theirs).unwrap();
                std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();
                run_part(TEST, "other-owner", &theirs, &[]);
                assert_eq!(std::fs::read_dir(&theirs).unwrap().count(), 0);
            }
        }
    }
}
