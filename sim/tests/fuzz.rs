//! Property-based fuzzing of the inputs `ehs` reads: the scenario loader (arbitrary bytes, and
//! structure-aware mutations of every bundled scenario followed by a very short run), the
//! `ehs law` CSV reader (`rowcsv` through `sim::lawcsv`) and the reference CSV reader
//! (`signals::Table`), on arbitrary bytes and mutations of valid files. Properties: no panic
//! (proptest fails the case on one), bounded work (a run does the steps asked for), every error a non-empty message naming
//! its input (scenario errors name the file), and every run that loads either gives finite
//! samples or says loudly that it is meaningless.
//!
//! Default case counts are small (CI: a few seconds). The long run:
//! `PROPTEST_CASES=5000 cargo test --release -p sim --test fuzz`.

use controller::models::dc_motor::DcMotor;
use controller::{Ehs, Model};
use proptest::prelude::*;
use sim::report::Health;
use sim::scenario::{BUNDLED, Scenario, ScenarioError, model_of};

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

const FILE: &str = "fuzz.toml";

fn check_error(e: &ScenarioError) {
    let shown = e.to_string();
    assert!(!shown.trim().is_empty(), "empty message: {e:?}");
    if let ScenarioError::Toml { file, .. } | ScenarioError::Invalid { file, .. } = e {
        assert_eq!(file, FILE, "{shown}");
        assert!(shown.starts_with(FILE), "{shown}");
    }
}

/// Loads `text` for model `M`; when it loads, runs 50 control periods: the run ends with a
/// message, or every sample is finite, or the run's health calls it meaningless.
fn load_and_run<M: Model>(text: &str) {
    match Scenario::<M>::from_toml_str(text, FILE, None) {
        Err(e) => check_error(&e),
        Ok(mut sc) => {
            sc.duration = sc.duration.min(50.0 * sc.sample_time);
            match sim::run::run(&sc, |_| {}) {
                Err(e) => assert!(!e.to_string().trim().is_empty()),
                Ok(res) => {
                    // The work asked for, no more: at most 50 steps, a logged sample at most per
                    // step.
                    assert!(
                        res.stats.steps <= 50 && res.samples.len() as u64 <= res.stats.steps + 1,
                        "{:?}",
                        res.stats
                    );
                    let h = Health::assess(&res.stats, &res.samples);
                    let finite = res.samples.iter().all(|s| {
                        [s.t, s.x1d, s.e1, s.u].iter().chain(&s.x).chain(&s.hat).chain(&s.truth).all(|v| v.is_finite())
                    });
                    assert!(finite || h.meaningless.is_some(), "non-finite samples, not flagged: {h:?}");
                }
            }
        }
    }
}

fn load_any(text: &str) {
    match model_of(text).as_deref() {
        Some("dc_motor") => load_and_run::<DcMotor>(text),
        _ => load_and_run::<Ehs>(text),
    }
}

/// Replacement values for a number: the ranges' edges and beyond, wrong types, huge arrays.
const NASTY: &[&str] = &[
    "0",
    "0.0",
    "-1",
    "-1.0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "1e100",
    "1e-100",
    "2",
    "\"text\"",
    "true",
    "[]",
    "[[1.0]]",
    "[[0.1, 2.0, 3.0]]",
    "{}",
    "{ bogus = 1.0 }",
    "18446744073709551615",
    "-9223372036854775808",
];

#[derive(Clone, Debug)]
enum Mutation {
    Delete(usize),
    Duplicate(usize),
    /// The k-th number of line i becomes NASTY[j].
    Number(usize, usize, usize),
    /// A key no table has, at line i.
    UnknownKey(usize),
    /// A 100,000-element array as the value of line i.
    HugeArray(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Delete),
        any::<usize>().prop_map(Mutation::Duplicate),
        (any::<usize>(), 0..4usize, 0..NASTY.len()).prop_map(|(i, k, j)| Mutation::Number(i, k, j)),
        any::<usize>().prop_map(Mutation::UnknownKey),
        any::<usize>().prop_map(Mutation::HugeArray),
    ]
}

/// Byte ranges of the number tokens of a line (outside comments).
fn numbers(line: &str) -> Vec<std::ops::Range<usize>> {
    let code = line.split('#').next().unwrap_or("");
    let b = code.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        let in_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !in_word {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b"._+-".contains(&b[i])) {
                i += 1;
            }
            out.push(s..i);
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &str, muts: &[Mutation]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for m in muts {
        if lines.is_empty() {
            break;
        }
        let n = lines.len();
        match *m {
            Mutation::Delete(i) => {
                lines.remove(i % n);
            }
            Mutation::Duplicate(i) => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            Mutation::Number(i, k, j) => {
                // the i-th line (cyclically) that holds a number
                let with: Vec<usize> = (0..n).filter(|&l| !numbers(&lines[l]).is_empty()).collect();
                if let Some(&l) = with.get(i % with.len().max(1)) {
                    let spans = numbers(&lines[l]);
                    let r = spans[k % spans.len()].clone();
                    lines[l].replace_range(r, NASTY[j]);
                }
            }
            Mutation::UnknownKey(i) => lines.insert(i % (n + 1), "bogus_key = 1.0".into()),
            Mutation::HugeArray(i) => {
                let l = &mut lines[i % n];
                if let Some(eq) = l.find('=') {
                    l.truncate(eq + 1);
                    l.push_str(&format!(" [{}1.0]", "1.0, ".repeat(100_000)));
                }
            }
        }
    }
    lines.join("\n")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(64), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn scenario_loader_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        load_any(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn scenario_loader_on_arbitrary_toml_like_text(text in "([a-z_.]{1,12} = ([-+]?[0-9.e]{1,8}|\"[a-z]*\"|\\[\\[[0-9., ]{0,12}\\]\\]|inf|nan|true)\n|\\[[a-z.]{1,12}\\]\n){0,12}") {
        load_any(&format!("name = \"f\"\ndescription = \"d\"\nduration = 0.01\n{text}"));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(48), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_bundled_scenarios_load_and_run_or_say_why(
        which in 0..BUNDLED.len(),
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        load_any(&apply(BUNDLED[which].1, &muts));
    }
}

// ---------------------------------------------------------------------------------------------
// CSV readers

const HEADER: &str = "x1,x2,x3,x4,wa,wb,wc,pa,pb,pc,ra,rb,Ps,a,rho1,rho2,rho3,rho4,r0,r1,r2,r3,r4";
const ROW: &str = "0.1,5,10,0.01,30,2,2,4.63e5,14,420,50,1.325,70,1e4,50,150,2000,1.5e-4,0,25,-3,-990,100";

fn law_csv(bytes: &[u8]) {
    let mut out = Vec::new();
    match sim::lawcsv::run::<Ehs>(bytes, &mut out) {
        Ok(summary) => {
            let rows = summary.rows;
            // one output row per input row, after the header
            let text = String::from_utf8(out).expect("utf-8 output");
            assert_eq!(text.lines().count(), rows + 1);
        }
        Err(e) => assert!(!e.to_string().trim().is_empty(), "{e:?}"),
    }
}

fn reference_csv(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    if let Err(e) = sim::signals::Table::from_csv_str(&text, "ref.csv") {
        let shown = e.to_string();
        assert!(shown.contains("ref.csv"), "the error does not name the input: {shown}");
    }
}

#[derive(Clone, Debug)]
enum CsvMutation {
    DeleteByte(usize),
    InsertByte(usize, u8),
    /// Field k of line i becomes one of the nasty cells.
    Cell(usize, usize, usize),
    DropField(usize),
    AddField(usize),
    DuplicateLine(usize),
}

const CELLS: &[&str] =
    &["", "x", "nan", "-inf", "1e309", "1e-320", "\"", "\"1\"", "1,2", "x1", "\u{feff}x1", " 1 ", "0x10", "1_0"];

fn csv_mutation() -> impl Strategy<Value = CsvMutation> {
    prop_oneof![
        any::<usize>().prop_map(CsvMutation::DeleteByte),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| CsvMutation::InsertByte(i, b)),
        (any::<usize>(), any::<usize>(), 0..CELLS.len()).prop_map(|(i, k, j)| CsvMutation::Cell(i, k, j)),
        any::<usize>().prop_map(CsvMutation::DropField),
        any::<usize>().prop_map(CsvMutation::AddField),
        any::<usize>().prop_map(CsvMutation::DuplicateLine),
    ]
}

fn apply_csv(text: &str, muts: &[CsvMutation]) -> Vec<u8> {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut tail: Vec<(usize, Option<u8>)> = Vec::new();
    for m in muts {
        let n = lines.len();
        match *m {
            CsvMutation::Cell(i, k, j) => {
                let mut f: Vec<String> = lines[i % n].split(',').map(str::to_string).collect();
                let len = f.len();
                f[k % len] = CELLS[j].to_string();
                lines[i % n] = f.join(",");
            }
            CsvMutation::DropField(i) => {
                if let Some(c) = lines[i % n].rfind(',') {
                    lines[i % n].truncate(c);
                }
            }
            CsvMutation::AddField(i) => lines[i % n].push_str(",1"),
            CsvMutation::DuplicateLine(i) => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            CsvMutation::DeleteByte(i) => tail.push((i, None)),
            CsvMutation::InsertByte(i, b) => tail.push((i, Some(b))),
        }
    }
    let mut bytes = lines.join("\n").into_bytes();
    for (i, b) in tail {
        let at = i % (bytes.len() + 1);
        match b {
            Some(b) => bytes.insert(at, b),
            None if at < bytes.len() => {
                bytes.remove(at);
            }
            None => {}
        }
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(256), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn law_csv_reader_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        law_csv(&bytes);
    }

    #[test]
    fn law_csv_reader_on_mutated_valid_files(muts in proptest::collection::vec(csv_mutation(), 1..5)) {
        let valid = format!("{HEADER}\n{ROW}\n{ROW}\n{ROW}\n");
        law_csv(&apply_csv(&valid, &muts));
    }

    #[test]
    fn reference_csv_reader_on_arbitrary_and_mutated_bytes(
        bytes in proptest::collection::vec(any::<u8>(), 0..300),
        muts in proptest::collection::vec(csv_mutation(), 1..5),
    ) {
        reference_csv(&bytes);
        reference_csv(&apply_csv("t,value\n0,0\n0.5,1\n1,1\n", &muts));
    }
}
