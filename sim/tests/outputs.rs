//! An output folder never swallows an input: a scenario file or a reference CSV stored in the
//! `--out` folder under a name the command writes (or clears) there is refused before anything
//! is touched, by name, through a symlinked folder and through a hard link; so is a merge into
//! one of the shards it reads.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ehs-outputs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn ehs(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ehs")).args(args).output().expect("ehs runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

const REF_CSV: &str = "t,value\n0,0\n0.1,0.01\n0.2,0.02\n";

fn scenario(csv: &str) -> String {
    format!("name = \"csvref\"\ndescription = \"d\"\nduration = 0.2\n[reference]\nkind = \"csv\"\ncsv = \"{csv}\"\n")
}

fn refused(o: &std::process::Output, input: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is an input of this command") && err.contains(input), "{err}");
}

#[test]
fn ehs_run_refuses_an_out_folder_holding_its_inputs() {
    // The reference CSV is the run's own timeseries.csv.
    let d = tmp("run-ref");
    std::fs::write(d.join("timeseries.csv"), REF_CSV).unwrap();
    std::fs::write(d.join("sc.toml"), scenario("timeseries.csv")).unwrap();
    let o = ehs(&["run", s(&d.join("sc.toml")), "--out", s(&d)]);
    refused(&o, "timeseries.csv");
    assert_eq!(std::fs::read_to_string(d.join("timeseries.csv")).unwrap(), REF_CSV, "input intact");

    // The scenario file is named like the run's report, reached through a symlinked folder.
    std::fs::write(d.join("ref.csv"), REF_CSV).unwrap();
    std::fs::write(d.join("report.json"), scenario("ref.csv")).unwrap();
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&d, d.with_extension("link")).unwrap();
        let o = ehs(&["run", s(&d.join("report.json")), "--out", s(&d.with_extension("link"))]);
        refused(&o, "report.json");
        let _ = std::fs::remove_file(d.with_extension("link"));
    }
    assert_eq!(std::fs::read_to_string(d.join("report.json")).unwrap(), scenario("ref.csv"));

    // A hard link to the reference CSV under an output's name in another folder.
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::hard_link(d.join("ref.csv"), out.join("metrics.csv")).unwrap();
    std::fs::write(d.join("sc2.toml"), scenario("ref.csv")).unwrap();
    let o = ehs(&["run", s(&d.join("sc2.toml")), "--out", s(&out)]);
    refused(&o, "ref.csv");
    assert_eq!(std::fs::read_to_string(d.join("ref.csv")).unwrap(), REF_CSV);

    // The same scenario into a clean folder runs.
    let o = ehs(&["run", s(&d.join("sc2.toml")), "--out", s(&d.join("clean"))]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn ehs_sweep_and_merge_refuse_to_write_over_what_they_read() {
    let d = tmp("sweep");
    std::fs::write(d.join("ref.csv"), REF_CSV).unwrap();
    let sc = scenario("ref.csv") + "[sweep]\ntransient = 0.1\nsteps = {}\ndrops = {}\n";
    std::fs::write(d.join("runs.csv"), &sc).unwrap();
    let o = ehs(&["sweep", s(&d.join("runs.csv")), "--runs", "2", "--out", s(&d)]);
    refused(&o, "runs.csv");
    assert_eq!(std::fs::read_to_string(d.join("runs.csv")).unwrap(), sc);

    // Two shards, then a merge into the first: refused, the shard intact.
    std::fs::write(d.join("sc.toml"), &sc).unwrap();
    let shards: Vec<PathBuf> = (0..2).map(|k| d.join(format!("s{k}"))).collect();
    for (k, dir) in shards.iter().enumerate() {
        let o = ehs(&["sweep", s(&d.join("sc.toml")), "--runs", "2", "--shard", &format!("{k}/2"), "--out", s(dir)]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let before = std::fs::read(shards[0].join("sweep.json")).unwrap();
    let o = ehs(&["sweep-merge", s(&shards[0]), s(&shards[1]), "--out", s(&shards[0])]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is the shard folder") && err.contains("write the merge elsewhere"), "{err}");
    assert_eq!(std::fs::read(shards[0].join("sweep.json")).unwrap(), before, "shard intact");
    let o = ehs(&["sweep-merge", s(&shards[0]), s(&shards[1]), "--out", s(&d.join("merged"))]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&d);
}
