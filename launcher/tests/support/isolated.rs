//! A test's own iceoryx2 root: the `xneck` processes a test starts live under it
//! (`XNECK_IPC_ROOT`), so no other test's launcher sees or cleans their files, and the test finds
//! them by name. Removed when dropped.

use std::path::{Path, PathBuf};
use std::process::Command;

/// An iceoryx2 root that belongs to one test.
#[derive(Debug)]
pub struct Isolated {
    root: PathBuf,
}

impl Isolated {
    /// A new, empty root of this test's own: a directory that did not exist (never one another
    /// user or an earlier run left), with a short path (iceoryx2's socket paths must fit 108 bytes).
    pub fn new() -> Self {
        let pid = std::process::id();
        for n in 0.. {
            let root = std::env::temp_dir().join(format!("xt{pid}-{n}"));
            if std::fs::create_dir(&root).is_ok() {
                return Self { root };
            }
        }
        unreachable!("some directory name is free")
    }

    /// The root.
    #[allow(dead_code)] // not every test file reads it
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `xneck` with this root.
    pub fn xneck(&self) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_xneck"));
        command.env("XNECK_IPC_ROOT", &self.root);
        command
    }

    /// Every file under this root or in /dev/shm whose name contains `run_id`.
    #[allow(dead_code)] // not every test file reads it
    pub fn files_of_run(&self, run_id: &str) -> Vec<PathBuf> {
        let mut found = Vec::new();
        let mut stack = vec![self.root.clone(), PathBuf::from("/dev/shm")];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                let path = entry.path();
                if entry.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(path);
                } else if entry.file_name().to_string_lossy().contains(run_id) {
                    found.push(path);
                }
            }
        }
        found
    }
}

impl Drop for Isolated {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}
