//! `ehs law --input … --output …` never destroys a file: the output may not be the input (same
//! path, symlink or hard link), and an error mid-way leaves an existing output as it was.

use std::path::{Path, PathBuf};
use std::process::Command;

const HEADER: &str = "x1,x2,x3,x4,wa,wb,wc,pa,pb,pc,ra,rb,Ps,a,rho1,rho2,rho3,rho4,r0,r1,r2,r3,r4";
const ROW: &str = "0.1,5,10,0.01,30,2,2,4.63e5,14,420,50,1.325,70,1e4,50,150,2000,1.5e-4,0,25,-3,-990,100";

fn ehs(args: &[&Path]) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ehs"));
    c.arg("law").arg("--input").arg(args[0]);
    if let Some(o) = args.get(1) {
        c.arg("--output").arg(o);
    }
    c.output().expect("runs")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ehs-law-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn files(d: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn the_output_may_not_be_the_input() {
    let d = dir("same");
    let input = d.join("rows.csv");
    let text = format!("{HEADER}\n{ROW}\n{ROW}\n");
    std::fs::write(&input, &text).unwrap();
    std::fs::hard_link(&input, d.join("hard.csv")).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(&input, d.join("soft.csv")).unwrap();
    let mut same = vec![input.clone(), d.join(".").join("rows.csv"), d.join("hard.csv")];
    if cfg!(unix) {
        same.push(d.join("soft.csv"));
    }
    for out in &same {
        let o = ehs(&[&input, out]);
        assert_eq!(o.status.code(), Some(2), "{}", out.display());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("is the input file") && err.contains("refusing to overwrite"), "{err}");
        assert_eq!(std::fs::read_to_string(&input).unwrap(), text, "input intact");
    }
    // The input through a symlink is still the input.
    #[cfg(unix)]
    {
        let o = ehs(&[&d.join("soft.csv"), &input]);
        assert_eq!(o.status.code(), Some(2));
    }
    assert_eq!(files(&d), ["hard.csv", "rows.csv", "soft.csv"][..same.len() - 1]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_error_mid_way_leaves_the_existing_output_untouched() {
    let d = dir("midway");
    let (input, output) = (d.join("rows.csv"), d.join("out.csv"));
    let bad = ROW.replacen("30", "3O", 1);
    std::fs::write(&input, format!("{HEADER}\n{ROW}\n{ROW}\n{bad}\n")).unwrap();
    std::fs::write(&output, "precious\n").unwrap();
    let o = ehs(&[&input, &output]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("row 3, column `wa`: `3O` is not a number"), "{err}");
    assert_eq!(std::fs::read_to_string(&output).unwrap(), "precious\n");
    assert_eq!(files(&d), ["out.csv", "rows.csv"], "no temporary file left");

    // A missing output is not created by a failed run.
    let fresh = d.join("fresh.csv");
    assert_eq!(ehs(&[&input, &fresh]).status.code(), Some(2));
    assert!(!fresh.exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_successful_run_replaces_the_output_and_keeps_a_symlink() {
    let d = dir("ok");
    let (input, output) = (d.join("rows.csv"), d.join("out.csv"));
    std::fs::write(&input, format!("{HEADER}\n{ROW}\n{ROW}\n")).unwrap();
    std::fs::write(&output, "old and much longer than the new output would ever be\n".repeat(100)).unwrap();
    let o = ehs(&[&input, &output]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&output).unwrap();
    assert_eq!(text.lines().count(), 3);
    assert!(text.starts_with("alpha1,") && text.lines().all(|l| !l.starts_with("old")), "{text}");
    // Same output on stdout.
    let o = ehs(&[&input]);
    assert_eq!(String::from_utf8(o.stdout).unwrap(), text);
    #[cfg(unix)]
    {
        let link = d.join("link.csv");
        std::os::unix::fs::symlink(&output, &link).unwrap();
        std::fs::write(&output, "old\n").unwrap();
        assert!(ehs(&[&input, &link]).status.success());
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link stays a link");
        assert_eq!(std::fs::read_to_string(&output).unwrap(), text, "its target is replaced");
        // Not a regular file: written directly, never renamed over.
        assert!(ehs(&[&input, Path::new("/dev/null")]).status.success());
        assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
    }
    assert!(files(&d).iter().all(|f| !f.ends_with(".tmp")), "{:?}", files(&d));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn unreadable_input_and_uncreatable_output_are_named() {
    let d = dir("paths");
    let input = d.join("rows.csv");
    let o = ehs(&[&d.join("absent.csv")]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with(&format!("ehs: {}: ", d.join("absent.csv").display())), "{err}");
    std::fs::write(&input, format!("{HEADER}\n{ROW}\n")).unwrap();
    let nowhere = d.join("no-such-dir").join("out.csv");
    let o = ehs(&[&input, &nowhere]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no-such-dir"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_reader_that_stops_early_is_not_an_error() {
    use std::io::BufRead;
    let d = dir("pipe");
    let input = d.join("rows.csv");
    std::fs::write(&input, format!("{HEADER}\n") + &format!("{ROW}\n").repeat(50_000)).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ehs"))
        .args(["law", "--input"])
        .arg(&input)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.starts_with("alpha1,"));
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&d);
}

/// Rows that are not `ok` are all written, then said on stderr with exit 1, as `codegen eval`
/// does; all `ok`: exit 0 and nothing on stderr.
#[test]
fn rows_that_are_not_ok_exit_1_with_a_summary() {
    let d = dir("status");
    let good = d.join("good.csv");
    std::fs::write(&good, format!("{HEADER}\n{ROW}\n{ROW}\n")).unwrap();
    let o = ehs(&[&good]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stderr.is_empty());
    // Row 2: a NaN cell; row 3: Ps = 0 with x3 = 10 (negative square-root argument).
    let bad_ps = ROW.replace(",70,1e4,", ",0,1e4,");
    let bad = d.join("bad.csv");
    std::fs::write(&bad, format!("{HEADER}\n{ROW}\n{}\n{bad_ps}\n", ROW.replacen("0.1", "nan", 1))).unwrap();
    let out = d.join("out.csv");
    let o = ehs(&[&bad, &out]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv: 2 of 3 rows not ok (non-finite-input 1, sqrt-domain 1), first at row 2"), "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    let statuses: Vec<&str> = text.lines().skip(1).map(|l| l.rsplit(',').next().unwrap()).collect();
    assert_eq!(statuses, ["ok", "non-finite-input", "sqrt-domain"]);
    let _ = std::fs::remove_dir_all(&d);
}

/// A failed write is the output's: named by the output asked for (not the input, not the
/// temporary file beside it).
#[test]
fn a_write_error_names_the_output() {
    let d = dir("full");
    let input = d.join("rows.csv");
    std::fs::write(&input, format!("{HEADER}\n{ROW}\n")).unwrap();
    let nowhere = d.join("no-such-dir").join("o.csv");
    let o = ehs(&[&input, &nowhere]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(err.contains(&format!("{}:", nowhere.display())) && !err.contains(".tmp"), "{err}");
    if Path::new("/dev/full").exists() {
        let o = ehs(&[&input, Path::new("/dev/full")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2));
        assert!(err.starts_with("ehs: /dev/full: ") && !err.contains("rows.csv"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
