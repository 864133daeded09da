//! What the tests that need an iceoryx2 root of their own share: a private temporary directory,
//! and running one part of a test in a child of the test binary with `XNECK_IPC_ROOT` set to it
//! (the root is read once per process, so each root needs a process; a child also works under
//! `cargo test`, where the tests of a binary share one process).

#![allow(dead_code)] // each test binary uses its part of this module

use std::os::unix::fs::DirBuilderExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use xneck_runtime::ipc::{IPC_ROOT_ENV, file_prefix, ipc_root};
use xneck_runtime::process::{ProcessArgs, SettingsArg};
use xneck_runtime::services::RunServices;

/// Set in a child: the part of its test it runs.
pub const PART: &str = "XNECK_TEST_PART";

/// The part of its test this process runs; `None` in the test itself. A child says its file
/// stem first, so that the test can remove what it leaves in /dev/shm should it fail.
pub fn part() -> Option<String> {
    let part = std::env::var(PART).ok()?;
    say(STEM, &stem());
    Some(part)
}

/// The tag of a child's [`stem`] line.
const STEM: &str = "xneck-test-stem";

/// A fresh private directory (0700) under /tmp, short (the root's length counts against the run
/// id's), removed with everything in it when dropped.
#[derive(Debug)]
pub struct TempRoot(pub PathBuf);

impl TempRoot {
    /// `/tmp/xnt-<pid>-<tag>/`.
    pub fn new(tag: &str) -> Self {
        let path = PathBuf::from(format!("/tmp/xnt-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::DirBuilder::new().mode(0o700).create(&path).unwrap();
        Self(path)
    }
}

impl Drop for TempRoot {
    /// Also removes what the runs of the children under it left in /dev/shm (nothing, unless
    /// the test failed).
    fn drop(&mut self) {
        let stems: Vec<String> = STEMS
            .lock()
            .map(|s| {
                s.iter().filter(|(root, _)| root.starts_with(&self.0)).map(|(_, stem)| stem.clone()).collect()
            })
            .unwrap_or_default();
        for stem in stems {
            remove_shm_files_of(&stem);
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The stems the children of [`run_part`] said, with their roots.
static STEMS: std::sync::Mutex<Vec<(PathBuf, String)>> = std::sync::Mutex::new(Vec::new());

/// Runs `part` of the test `test` (its function name) in a child of this test binary with
/// `XNECK_IPC_ROOT` set to `root` and `env` added; panics unless the child passes. Returns what
/// it printed on stdout.
pub fn run_part(test: &str, part: &str, root: &Path, env: &[(&str, String)]) -> String {
    let mut command = child(test, part);
    command.env(IPC_ROOT_ENV, root);
    for (key, value) in env {
        command.env(key, value);
    }
    let output = command.output().unwrap();
    note_stems(root, &String::from_utf8_lossy(&output.stdout));
    passed(output, part)
}

/// Notes the stems a child under `root` said in `stdout`: dropping the root removes their files
/// in /dev/shm. For children started with [`child`] ([`run_part`] notes its own).
pub fn note_stems(root: &Path, stdout: &str) {
    if let Ok(mut stems) = STEMS.lock() {
        stems.extend(tagged(stdout, STEM).into_iter().map(|stem| (root.to_path_buf(), stem.to_string())));
    }
}

/// The command that runs `part` of `test` in a child of this test binary (stdout piped, stderr
/// shown); set its root yourself.
pub fn child(test: &str, part: &str) -> Command {
    let mut command = Command::new(std::env::current_exe().unwrap());
    command
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(PART, part)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    command
}

/// The stdout of a child that passed; panics with its output otherwise, after removing what
/// its runs left in /dev/shm (its root is the test's to remove).
pub fn passed(output: Output, part: &str) -> String {
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    if !output.status.success() {
        remove_shm_files(&stdout);
    }
    assert!(output.status.success(), "part '{part}' failed ({}):\n{stdout}", output.status);
    stdout
}

/// Removes the /dev/shm files of the stems a child said.
pub fn remove_shm_files(stdout: &str) {
    for stem in tagged(stdout, STEM) {
        remove_shm_files_of(stem);
    }
}

fn remove_shm_files_of(stem: &str) {
    for entry in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if entry.file_name().to_string_lossy().starts_with(stem) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Prints `tag text` on a line of its own (libtest's "test … " before it has no newline) for
/// the test to find with [`tagged`].
pub fn say(tag: &str, text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    writeln!(out, "\n{tag} {text}").unwrap();
    out.flush().unwrap();
}

/// What a child printed with [`say`] under `tag` (among the test harness's lines).
pub fn tagged<'a>(stdout: &'a str, tag: &str) -> Vec<&'a str> {
    stdout.lines().filter_map(|l| l.strip_prefix(tag)?.strip_prefix(' ')).collect()
}

/// What every file name of this process's runs starts with, `xneck<uid>…_`.
pub fn stem() -> String {
    let prefix = file_prefix(&RunServices::new("r").unwrap());
    prefix.strip_suffix("r_").unwrap().to_string()
}

/// Files of this process's root in /dev/shm, and regular files under the root: none should be
/// left once a part's runs are finished.
pub fn files_of_this_root() -> Vec<PathBuf> {
    let stem = stem();
    let mut found: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&stem))
        .map(|e| e.path())
        .collect();
    let mut stack = vec![ipc_root()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            if entry.file_type().unwrap().is_dir() {
                stack.push(entry.path());
            } else {
                found.push(entry.path());
            }
        }
    }
    found
}

/// Sets the times of `paths` to an hour ago, as if their run had ended long before (by path:
/// some are sockets).
pub fn age(paths: &[PathBuf]) {
    let old = nix::sys::time::TimeVal::new(
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs() as i64 - 3600,
        0,
    );
    for path in paths {
        nix::sys::stat::utimes(path, &old, &old).unwrap();
    }
}

/// The arguments of a supervised process of run `run_id` whose ready wait (an hour) only its
/// stop flag or the handshake ends.
pub fn supervised(run_id: &str) -> ProcessArgs {
    ProcessArgs {
        run_id: run_id.into(),
        ipc_domain: None,
        supervised: true,
        ready_timeout_ms: 3_600_000,
        settings: SettingsArg::default(),
    }
}
