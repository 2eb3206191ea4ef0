//! Snapshot of the generated code of every model: `tests/fixtures/<model>/expected.rs` must equal
//! a fresh generation, for review in diffs. `UPDATE_SNAPSHOTS=1 cargo test -p codegen --test
//! snapshots` overwrites them (only the exact value `1` does; anything else shows the diff).
//!
//! The controller's models are generated with the label `build.rs` gives them
//! (`controller/models/<name>.model`, named from the workspace root), so their snapshot is byte for byte what the controller compiles
//! (`controller/tests/generated.rs` checks that side).

use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// (label the generator is given, file on disk, snapshot folder name)
fn models() -> Vec<(String, PathBuf, String)> {
    let mut out = Vec::new();
    let mut add = |dir: &str, label_dir: &str| {
        let mut files: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "model"))
            .collect();
        files.sort();
        for f in files {
            let stem = f.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
            out.push((format!("{label_dir}/{stem}.model"), f, stem));
        }
    };
    add("controller/models", "controller/models");
    add("controller/tests/fixtures", "controller/tests/fixtures");
    add("codegen/tests/fixtures", "fixtures");
    out
}

fn diff(name: &str, snapshot: &str, fresh: &str) -> String {
    let text = similar::TextDiff::from_lines(snapshot, fresh)
        .unified_diff()
        .context_radius(3)
        .header(&format!("{name} (checked in)"), "fresh generation")
        .to_string();
    let lines: Vec<&str> = text.lines().collect();
    if lines.len() <= 80 { text } else { format!("{}\n… {} more lines", lines[..80].join("\n"), lines.len() - 80) }
}

#[test]
fn every_snapshot_is_current() {
    let update = overwrite_requested(std::env::var("UPDATE_SNAPSHOTS").ok().as_deref());
    let mut stale = Vec::new();
    let models = models();
    assert!(models.len() >= 9, "found only {} models", models.len());
    for (label, file, stem) in &models {
        let src = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let fresh = codegen::generate_source(label, &src).unwrap_or_else(|e| panic!("{e}"));
        assert!(fresh.starts_with("// @generated"), "{label}: no @generated header");
        let snap = root().join("codegen/tests/fixtures").join(stem).join("expected.rs");
        if update {
            codegen::write_if_changed(&snap, &fresh).expect("write snapshot");
            continue;
        }
        let old = std::fs::read_to_string(&snap).unwrap_or_default();
        if old != fresh {
            stale.push(diff(&snap.display().to_string(), &old, &fresh));
        }
    }
    assert!(
        stale.is_empty(),
        "{} snapshot(s) stale: rerun with UPDATE_SNAPSHOTS=1 and review the diff\n{}",
        stale.len(),
        stale.join("\n")
    );
}

/// Only `UPDATE_SNAPSHOTS=1` overwrites: a stray `UPDATE_SNAPSHOTS=0` or `=true` must not.
fn overwrite_requested(v: Option<&str>) -> bool {
    v == Some("1")
}

#[test]
fn only_the_exact_value_1_overwrites() {
    for (v, want) in [
        (Some("1"), true),
        (Some("true"), false),
        (Some("0"), false),
        (Some(""), false),
        (Some(" 1"), false),
        (None, false),
    ] {
        assert_eq!(overwrite_requested(v), want, "{v:?}");
    }
}
