//! The checked-in copy of the generated paper law (`controller/generated/ehs.rs`, for review in
//! diffs) must equal a fresh generation from `models/ehs.model`, and so must the copy that
//! `build.rs` compiled. Run with `UPDATE_SNAPSHOTS=1` to overwrite the checked-in copy.

use std::path::Path;

/// A unified diff (3 lines of context) of the snapshot against the fresh generation, at most
/// 80 lines of it.
fn diff(snapshot: &str, fresh: &str) -> String {
    let text = similar::TextDiff::from_lines(snapshot, fresh)
        .unified_diff()
        .context_radius(3)
        .header("controller/generated/ehs.rs (checked in)", "fresh generation")
        .to_string();
    let lines: Vec<&str> = text.lines().collect();
    if lines.len() <= 80 { text } else { format!("{}\n… {} more lines", lines[..80].join("\n"), lines.len() - 80) }
}

#[test]
fn checked_in_law_is_current() {
    let fresh = codegen::generate(Path::new("models/ehs.model")).unwrap_or_else(|e| panic!("{e}"));
    let snap_path = Path::new("generated/ehs.rs");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        codegen::write_if_changed(snap_path, &fresh).expect("write snapshot");
        return;
    }
    let snap = std::fs::read_to_string(snap_path).unwrap_or_default();
    assert!(
        snap == fresh,
        "controller/generated/ehs.rs is stale: rerun with UPDATE_SNAPSHOTS=1 and review the diff\n{}",
        diff(&snap, &fresh)
    );
    let compiled = include_str!(concat!(env!("OUT_DIR"), "/ehs.rs"));
    assert_eq!(compiled, fresh, "build.rs output differs from a fresh generation");
    assert!(fresh.starts_with("// @generated"));
}
