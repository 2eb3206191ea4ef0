//! A name added to `controller/models/ehs.model` must not break the build of anything: the
//! library, the CLIs, the tests and the benches (the hand-written code uses the frozen published
//! model's types, tests take the published numbers by name). This copies the tracked tree into
//! `target/model-edit/`, adds an estimated parameter `wd` (`dot x2 = … - wd * x2 * x2`) and runs
//! `cargo check --workspace --all-targets` there, offline, in its own target directory.
//!
//! A whole second build (about 5 minutes on 2 cores), so it is not part of `cargo test`'s
//! default run: `cargo test --test model_edit_build -- --ignored`, which `.ci/run` runs after
//! `cargo test --workspace`.

use std::path::Path;
use std::process::Command;

#[test]
#[ignore = "a second full build (~5 min): cargo test --test model_edit_build -- --ignored"]
fn a_parameter_added_to_the_paper_model_still_builds_everything() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = root.join("target/model-edit");
    let tree = work.join("tree");
    let _ = std::fs::remove_dir_all(&tree);
    let files = Command::new("git").args(["ls-files", "-z"]).current_dir(root).output().expect("git runs");
    assert!(files.status.success(), "git ls-files: {}", String::from_utf8_lossy(&files.stderr));
    for f in files.stdout.split(|&b| b == 0).filter(|f| !f.is_empty()) {
        let rel = Path::new(std::str::from_utf8(f).expect("UTF-8 path"));
        let to = tree.join(rel);
        std::fs::create_dir_all(to.parent().expect("a file has a folder")).unwrap();
        std::fs::copy(root.join(rel), &to).unwrap();
    }
    let model = tree.join("controller/models/ehs.model");
    let src = std::fs::read_to_string(&model).unwrap();
    let edited = src
        .replacen("    pc;", "    pc,\n    /// wd, quadratic drag [1/rad]\n    wd;", 1)
        .replacen("dot x2 = wa * x3 - wb * x2 - wc;", "dot x2 = wa * x3 - wb * x2 - wc - wd * x2 * x2;", 1);
    assert!(edited.contains("wd;") && edited.contains("wd * x2 * x2"), "the edit applies to the model file");
    std::fs::write(&model, edited).unwrap();
    let out = Command::new(env!("CARGO"))
        .args(["check", "--workspace", "--all-targets", "--offline", "--quiet"])
        .current_dir(&tree)
        .env("CARGO_TARGET_DIR", work.join("target"))
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "with `wd` added to ehs.model the tree no longer builds:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
