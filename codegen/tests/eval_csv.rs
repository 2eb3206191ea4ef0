//! `codegen eval` streams through `rowcsv`: the values are bit-identical to the old 17-digit
//! output, the error messages are the old ones, a duplicate column is refused, and the output
//! file is never the input nor left half-written.

mod common;

use codegen::Derived;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

const NOMINAL: [(&str, f64); 23] = [
    ("x1", 0.1),
    ("x2", 5.0),
    ("x3", 10.0),
    ("x4", 0.01),
    ("wa", 30.0),
    ("wb", 2.0),
    ("wc", 2.0),
    ("pa", 4.63e5),
    ("pb", 14.0),
    ("pc", 420.0),
    ("ra", 50.0),
    ("rb", 1.325),
    ("Ps", 70.0),
    ("a", 1e4),
    ("rho1", 50.0),
    ("rho2", 150.0),
    ("rho3", 2000.0),
    ("rho4", 1.5e-4),
    ("r0", 0.0),
    ("r1", 25.0),
    ("r2", -3.0),
    ("r3", -990.0),
    ("r4", 100.0),
];

fn paper() -> Derived {
    common::derive_file(&common::models_dir().join("ehs.model"))
}

fn codegen(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_codegen")).args(args).output().expect("runs")
}

fn eval(input: &Path, output: Option<&Path>) -> std::process::Output {
    let model = common::models_dir().join("ehs.model");
    let mut args = vec!["eval".as_ref(), model.as_os_str(), "--input".as_ref(), input.as_os_str()];
    if let Some(o) = output {
        args.extend(["--output".as_ref(), o.as_os_str()]);
    }
    codegen(&args)
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("codegen-eval-{name}-{}", std::process::id()));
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

/// `codegen eval` as it was before `rowcsv` (csv::StringRecord, `eval_all`, `{:.16e}`), the
/// message prefixed by `codegen: ` as main prints it: the oracle for values and errors.
fn old_eval(d: &Derived, input: &Path) -> Result<String, String> {
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(input)
        .map_err(|e| format!("{}: {e}", input.display()))?;
    let headers = rd.headers().map_err(|e| format!("{}: {e}", input.display()))?.clone();
    let symbols: Vec<String> = d.arena.symbols().to_vec();
    let input_sym = d.model.input.name.clone();
    let mut cols = Vec::new();
    for s in &symbols {
        if *s == input_sym {
            cols.push(None);
            continue;
        }
        let i =
            headers.iter().position(|h| h == s).ok_or_else(|| format!("{}: missing column `{s}`", input.display()))?;
        cols.push(Some(i));
    }
    let outputs = codegen::csv_outputs(&d.law);
    let names: Vec<&str> = outputs.iter().map(|o| o.0.as_str()).collect();
    let mut out = names.join(",") + ",status\n";
    let last = outputs.iter().map(|o| o.1).max().unwrap_or(codegen::Id(0));
    for (row, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| format!("{}: row {}: {e}", input.display(), row + 1))?;
        let mut vals = vec![0.0; symbols.len()];
        for (k, c) in cols.iter().enumerate() {
            if let Some(i) = c {
                let cell = rec.get(*i).unwrap_or("");
                vals[k] = cell.parse::<f64>().map_err(|_| {
                    format!("{}: row {}, column `{}`: `{cell}` is not a number", input.display(), row + 1, symbols[k])
                })?;
            }
        }
        let v = d.arena.eval_all(last.max(d.law.d0), &vals);
        let line: Vec<String> = outputs.iter().map(|o| format!("{:.16e}", v[o.1.index()])).collect();
        // The status from the row itself (the paper's g = sqrt(Ps − x3·tanh(a·x4/2))), in the
        // checked API's order.
        let x = |n: &str| vals[d.arena.symbol_index(n).unwrap()];
        let g2 = x("Ps") - x("x3") * (x("a") * x("x4") / 2.0).tanh();
        let status = if !(0..symbols.len()).filter(|&k| symbols[k] != input_sym).all(|k| vals[k].is_finite()) {
            "non-finite-input"
        } else if g2.is_nan() || g2 < 0.0 {
            "sqrt-domain"
        } else if v[d.law.d.index()].is_finite()
            && v[d.law.d0.index()].is_finite()
            && v[d.law.d.index()].abs().partial_cmp(&(1e-3 * v[d.law.d0.index()].abs()))
                != Some(std::cmp::Ordering::Greater)
        {
            "singular-D"
        } else if !outputs.iter().all(|o| v[o.1.index()].is_finite()) {
            "non-finite-output"
        } else {
            "ok"
        };
        out += &(line.join(",") + "," + status + "\n");
    }
    Ok(out)
}

fn new_eval(input: &Path) -> Result<String, String> {
    let o = eval(input, None);
    let text = String::from_utf8(o.stdout).unwrap();
    // Exit 1 exactly when a row is not ok, with the count on stderr.
    let bad = text.lines().skip(1).filter(|l| !l.ends_with(",ok")).count();
    if o.status.success() || o.status.code() == Some(1) {
        assert_eq!(o.status.code(), Some(if bad > 0 { 1 } else { 0 }), "{bad} rows not ok");
        let err = String::from_utf8(o.stderr).unwrap();
        assert_eq!(bad > 0, err.contains(&format!("{bad} of {} rows not ok", text.lines().count() - 1)), "{err}");
        Ok(text)
    } else {
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8(o.stderr).unwrap();
        Err(err.trim_end().strip_prefix("codegen: ").expect("prefixed").to_string())
    }
}

/// Rows scattered around NOMINAL (columns shuffled, one extra), some out of the sqrt domain,
/// non-finite, zero, subnormal or huge.
fn random_rows(n: usize, seed: u64) -> String {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let order: Vec<usize> = (0..23).rev().collect();
    let mut text = order.iter().map(|&k| NOMINAL[k].0).collect::<Vec<_>>().join(",") + ",note\n";
    for i in 0..n {
        let mut row: Vec<f64> =
            NOMINAL.iter().map(|v| v.1 * rng.random_range(0.5..1.5) + rng.random_range(-1.0..1.0)).collect();
        match i % 40 {
            0 => row[2] = 1e9,
            1 => row[rng.random_range(0..23)] = f64::NAN,
            2 => row[rng.random_range(0..23)] = f64::INFINITY,
            3 => row[4] = 0.0,
            4 => row[rng.random_range(0..23)] = -5e-324,
            5 => row[rng.random_range(0..23)] *= 1e300,
            _ => {}
        }
        let cells: Vec<String> = order.iter().map(|&k| format!("{:e}", row[k])).collect();
        text += &format!("{} ,row{i}\n", cells.join(","));
    }
    text
}

fn assert_same_values(old: &str, new: &str) {
    let (old, new): (Vec<&str>, Vec<&str>) = (old.lines().collect(), new.lines().collect());
    assert_eq!(old.len(), new.len());
    assert_eq!(old[0], new[0], "header");
    for (r, (o, n)) in old.iter().zip(&new).enumerate().skip(1) {
        let (o, n): (Vec<&str>, Vec<&str>) = (o.split(',').collect(), n.split(',').collect());
        assert_eq!(o.len(), n.len(), "row {r}");
        assert_eq!(o.last(), n.last(), "row {r}: status");
        for (c, (a, b)) in o.iter().zip(&n).enumerate().take(o.len() - 1) {
            let (a, b): (f64, f64) = (a.parse().unwrap(), b.parse().unwrap());
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "row {r} col {c}: {a:e} vs {b:e}");
        }
    }
}

#[test]
fn reachable_eval_into_matches_eval_all_bit_for_bit() {
    let d = paper();
    let outs = codegen::law_outputs(&d.law);
    let roots: Vec<codegen::Id> = outs.iter().map(|o| o.1).collect();
    let last = *roots.iter().max().unwrap();
    let order = d.arena.reachable(&roots);
    assert!(order.windows(2).all(|w| w[0] < w[1]) && order.len() < last.index() + 1, "{}", order.len());
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut v = vec![f64::NAN; d.arena.len()];
    for _ in 0..2000 {
        let vals: Vec<(&str, f64)> = NOMINAL.iter().map(|(n, x)| (*n, x * rng.random_range(0.5..1.5))).collect();
        let syms = common::env(&d, &vals);
        let all = d.arena.eval_all(last, &syms);
        d.arena.eval_into(&order, &syms, &mut v);
        for &r in &roots {
            assert_eq!(all[r.index()].to_bits(), v[r.index()].to_bits());
        }
    }
}

#[test]
fn output_values_are_bit_identical_to_the_17_digit_format() {
    let d = dir("values");
    let input = d.join("rows.csv");
    std::fs::write(&input, random_rows(4000, 11)).unwrap();
    let (old, new) = (old_eval(&paper(), &input).unwrap(), new_eval(&input).unwrap());
    assert_same_values(&old, &new);
    assert!(new.len() < old.len());
    // The same through --output.
    let out = d.join("out.csv");
    // Rows out of the domain: exit 1, the file still written whole.
    assert_eq!(eval(&input, Some(&out)).status.code(), Some(1));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), new);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn error_messages_are_those_of_the_old_reader() {
    let d = dir("errors");
    let good = random_rows(3, 1);
    let lines: Vec<&str> = good.lines().collect();
    let with = |k: usize, line: &str| {
        let mut l = lines.clone();
        l[k] = line;
        l.join("\n") + "\n"
    };
    let cells: Vec<&str> = lines[2].split(',').collect();
    let row = |i: usize, v: &str| {
        let mut c = cells.clone();
        c[i] = v;
        c.join(",")
    };
    let invalid = |text: String, at: &[u8], byte: u8| {
        let mut b = text.into_bytes();
        let i = b.windows(at.len()).position(|w| w == at).unwrap();
        b[i] = byte;
        b
    };
    let cases: Vec<Vec<u8>> = vec![
        Vec::new(),
        (lines[0].to_string() + "\n").into_bytes(),
        with(0, &lines[0].replace("rho3", "rho 3")).into_bytes(),
        with(2, &row(5, " 1.5x ")).into_bytes(),
        with(2, &row(5, "")).into_bytes(),
        with(2, &row(5, "\u{a0}2.5\u{2003}")).into_bytes(),
        with(2, &row(23, "caf\u{e9}")).into_bytes(),
        with(2, &cells[..20].join(",")).into_bytes(),
        with(2, &(lines[2].to_string() + ",extra")).into_bytes(),
        with(0, &lines[0].replace("r4", " r4 ")).into_bytes(),
        invalid(with(2, &row(23, "@@")), b"@@", 0xff),
        invalid(with(0, &lines[0].replace("note", "n@te")), b"@", 0xc3),
    ];
    let model = paper();
    let input = d.join("case.csv");
    for (i, case) in cases.iter().enumerate() {
        std::fs::write(&input, case).unwrap();
        let (old, new) = (old_eval(&model, &input), new_eval(&input));
        match (&old, &new) {
            (Ok(o), Ok(n)) => assert_same_values(o, n),
            _ => assert_eq!(old, new, "case {i}"),
        }
    }
    let missing = d.join("absent.csv");
    assert_eq!(old_eval(&model, &missing), new_eval(&missing));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_duplicate_column_is_an_error_naming_it() {
    let d = dir("dup");
    let input = d.join("rows.csv");
    let text = random_rows(2, 5);
    let (header, rest) = text.split_once('\n').unwrap();
    let dup = format!("{},x2\n", header) + &rest.lines().map(|l| l.to_string() + ",1\n").collect::<String>();
    std::fs::write(&input, dup).unwrap();
    let err = new_eval(&input).unwrap_err();
    assert_eq!(err, format!("{}: column `x2` appears twice in the header (fields 22 and 25)", input.display()));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_output_may_not_be_the_input_and_errors_leave_it_untouched() {
    let d = dir("same");
    let input = d.join("rows.csv");
    let text = random_rows(5, 2);
    std::fs::write(&input, &text).unwrap();
    std::fs::hard_link(&input, d.join("hard.csv")).unwrap();
    let mut same = vec![input.clone(), d.join(".").join("rows.csv"), d.join("hard.csv")];
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&input, d.join("soft.csv")).unwrap();
        same.push(d.join("soft.csv"));
    }
    for out in &same {
        let o = eval(&input, Some(out));
        assert_eq!(o.status.code(), Some(2), "{}", out.display());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("is the input file") && err.contains("refusing to overwrite"), "{err}");
        assert_eq!(std::fs::read_to_string(&input).unwrap(), text, "input intact");
    }

    // A bad cell in the last row: the existing output stays as it was, no temporary is left.
    let bad = d.join("bad.csv");
    let (head, last) = text.trim_end().rsplit_once('\n').unwrap();
    std::fs::write(&bad, format!("{head}\noops{}\n", &last[last.find(',').unwrap()..])).unwrap();
    let output = d.join("out.csv");
    std::fs::write(&output, "precious\n").unwrap();
    let o = eval(&bad, Some(&output));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("row 5, column `r4`: `oops` is not a number"), "{err}");
    assert_eq!(std::fs::read_to_string(&output).unwrap(), "precious\n");
    let fresh = d.join("fresh.csv");
    assert_eq!(eval(&bad, Some(&fresh)).status.code(), Some(2));
    assert!(!fresh.exists());
    let mut expect = vec!["bad.csv", "hard.csv", "out.csv", "rows.csv"];
    if cfg!(unix) {
        expect.push("soft.csv");
    }
    assert_eq!(files(&d), expect, "no temporary file left");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_uncreatable_output_is_named_and_a_closed_pipe_is_not_an_error() {
    use std::io::BufRead;
    let d = dir("pipe");
    let input = d.join("rows.csv");
    std::fs::write(&input, random_rows(20_000, 4)).unwrap();
    let nowhere = d.join("no-such-dir").join("out.csv");
    let o = eval(&input, Some(&nowhere));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-dir"));

    let model = common::models_dir().join("ehs.model");
    let mut child = Command::new(env!("CARGO_BIN_EXE_codegen"))
        .arg("eval")
        .arg(&model)
        .arg("--input")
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

/// A divisor of the model at zero whose ∞ reaches D (`u / x1` at x1 = 0: D = 1/x1) is a
/// non-finite output, not a singular D: singular-D means a finite D too small for the input's
/// gain. At x1 = 0.5 the same model is ok, and a finite D at 0 is singular-D.
#[test]
fn an_infinite_or_nan_d_is_a_non_finite_output_not_a_singular_one() {
    let d = dir("inf-d");
    let model = d.join("pole.model");
    std::fs::write(
        &model,
        "states x1, x2;\ninput u;\nestimated p;\nknown c;\ngains rho1, rho2;\n\
         dot x1 = x2;\ndot x2 = c * u / x1 + p;\n",
    )
    .unwrap();
    let input = d.join("rows.csv");
    std::fs::write(
        &input,
        "x1,x2,p,c,rho1,rho2,r0,r1,r2\n0,0.1,1,2,10,10,0.1,0,0\n0.5,0.1,1,2,10,10,0.1,0,0\n0.5,0.1,1,0,10,10,0.1,0,0\n",
    )
    .unwrap();
    let o = codegen(&["eval".as_ref(), model.as_os_str(), "--input".as_ref(), input.as_os_str()]);
    let out = String::from_utf8_lossy(&o.stdout);
    let statuses: Vec<&str> = out.lines().skip(1).map(|l| l.rsplit(',').next().unwrap()).collect();
    assert_eq!(statuses, ["non-finite-output", "ok", "singular-D"], "{out}");
    assert_eq!(o.status.code(), Some(1), "rows not ok: exit 1");
    let _ = std::fs::remove_dir_all(&d);
}
