//! ARCHITECTURE.md's crate table is the crate graph: every workspace crate has a row, and the
//! workspace crates a row says it depends on are exactly its normal dependencies in
//! `cargo metadata` ("all" in a row: every other workspace crate but the tests).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// Workspace crate → its normal (not dev, not build) workspace dependencies, as `cargo metadata`
/// reports them.
fn crate_graph(root: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(root)
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let metadata: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let packages = metadata["packages"].as_array().expect("packages");
    let names: BTreeSet<String> = packages.iter().map(|p| p["name"].as_str().unwrap().to_string()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| d["name"].as_str().unwrap().to_string())
                .filter(|d| names.contains(d))
                .collect();
            (p["name"].as_str().unwrap().to_string(), deps)
        })
        .collect()
}

/// The table's rows: crate → the workspace crates its "depends on" column names (short names
/// without `xneck-`; what follows "dev:" is not a normal dependency).
fn documented_graph(text: &str, crates: &BTreeSet<String>) -> BTreeMap<String, BTreeSet<String>> {
    let short = |name: &str| format!("xneck-{name}");
    text.lines()
        .filter(|l| l.starts_with("| `xneck-"))
        .map(|line| {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            let name = cells[1].split('`').nth(1).expect("the crate's name in backticks").to_string();
            let column = cells[cells.len() - 2];
            let normal = column.split("dev:").next().unwrap_or_default();
            let deps = if normal.trim() == "all" {
                crates.iter().filter(|c| **c != name && c.as_str() != "xneck-tests").cloned().collect()
            } else {
                normal.split([',', ';']).map(|w| short(w.trim())).filter(|w| crates.contains(w)).collect()
            };
            (name, deps)
        })
        .collect()
}

#[test]
fn the_crate_table_of_architecture_md_is_the_crate_graph() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace root");
    let graph = crate_graph(root);
    let crates: BTreeSet<String> = graph.keys().cloned().collect();
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let documented = documented_graph(&text, &crates);
    assert_eq!(
        documented.keys().collect::<Vec<_>>(),
        graph.keys().collect::<Vec<_>>(),
        "every workspace crate has one row in ARCHITECTURE.md, and no other crate does"
    );
    for (name, deps) in &graph {
        assert_eq!(&documented[name], deps, "ARCHITECTURE.md's dependencies of {name}");
    }
}

#[test]
fn the_table_reader_sees_a_wrong_row() {
    let crates: BTreeSet<String> = ["xneck-common", "xneck-plant"].iter().map(|s| s.to_string()).collect();
    let table = "| `xneck-plant` (`plant/`) | plants | common, nalgebra; dev: plant |\n";
    let read = documented_graph(table, &crates);
    assert_eq!(read["xneck-plant"], ["xneck-common".to_string()].into_iter().collect());
    assert_ne!(read["xneck-plant"], BTreeSet::new());
}
