//! `ehs run A --out D` then `ehs run B --out D`: D holds B's outputs only (A's figures, which B
//! does not draw, are removed), and files `ehs run` does not write are left alone.

use std::process::Command;

#[test]
fn a_second_run_into_the_same_folder_leaves_none_of_the_first_runs_figures() {
    let dir = std::env::temp_dir().join(format!("ehs-run-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::write(dir.join("notes.txt"), "mine").expect("user file");
    let run = |scenario: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_ehs"))
            .args(["run", scenario, "--out"])
            .arg(&dir)
            .output()
            .expect("ehs runs");
        assert!(out.status.success(), "{scenario}: {}", String::from_utf8_lossy(&out.stderr));
    };
    run("valve-limits");
    assert!(dir.join("limits.png").exists() && dir.join("fig7_estimates.png").exists());
    let short = dir.join("short.toml");
    std::fs::write(
        &short,
        "name = \"short-fixed\"\ndescription = \"fixed estimates, 0.2 s\"\nduration = 0.2\n[controller]\nmode = \"fixed\"\n",
    )
    .expect("scenario");
    run(short.to_str().expect("utf-8"));
    assert!(!dir.join("limits.png").exists(), "the first run's limit figure is gone");
    assert!(!dir.join("fig7_estimates.png").exists(), "the first run's estimate figure is gone");
    assert!(dir.join("fig8_position.png").exists() && dir.join("timeseries.csv").exists());
    assert_eq!(std::fs::read_to_string(dir.join("notes.txt")).expect("kept"), "mine");
    std::fs::remove_dir_all(&dir).ok();
}
