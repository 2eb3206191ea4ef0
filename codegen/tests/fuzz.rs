//! Property tests of the model parser and the generator: arbitrary bytes, and structure-aware
//! mutations of every bundled model file (tokens and lines deleted, duplicated or swapped,
//! deep nesting, huge numbers, odd identifiers inserted), through parse + derive + emit.
//! Each case must end in generated code or in an error with `file:line:col`: a panic fails the
//! test (no catch_unwind), and a case that derives stays within a work bound: at most
//! [`NODES_PER_BYTE`] arena nodes per byte of source (the bundled models take < 1).
//!
//! The default case count keeps CI short; the long run is
//! `PROPTEST_CASES=20000 cargo test --release -p codegen --test fuzz`.

use proptest::prelude::*;

fn sources() -> Vec<(String, String)> {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Vec::new();
    for dir in ["controller/models", "controller/tests/fixtures"] {
        let mut files: Vec<_> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "model"))
            .collect();
        files.sort();
        for f in files {
            out.push((f.display().to_string(), std::fs::read_to_string(&f).unwrap()));
        }
    }
    assert!(out.len() >= 9);
    out
}

/// Arena nodes a derived case may take per byte of its source (plus 100 bytes): linear, far
/// above the bundled models' < 1 (ehs: 289 nodes for ≈ 650 bytes), and far below a blow-up
/// (the generator's own cap is 10⁶ nodes of the lowered model, whatever its length).
const NODES_PER_BYTE: usize = 1000;

fn check(src: &str) {
    match codegen::Derived::from_source("f.model", src) {
        Ok(d) => {
            let nodes = d.arena.len();
            assert!(nodes <= NODES_PER_BYTE * (src.len() + 100), "{nodes} arena nodes for\n{src}");
            let code = d.code("f.model");
            assert!(code.starts_with("// @generated"));
        }
        Err(e) => {
            let s = e.to_string();
            // file:line:col: reason, line ≥ 1 (column 1 for "missing …" at the end).
            let mut parts = s.splitn(4, ':');
            assert_eq!(parts.next(), Some("f.model"), "{s}");
            let line: usize = parts.next().and_then(|l| l.parse().ok()).unwrap_or_else(|| panic!("no line: {s}"));
            let col: usize = parts.next().and_then(|c| c.parse().ok()).unwrap_or_else(|| panic!("no column: {s}"));
            assert!(line >= 1 && col >= 1, "{s}");
            assert!(parts.next().is_some_and(|m| m.trim().len() > 3), "no reason: {s}");
        }
    }
}

/// Tokens roughly as a model writer types them (words, numbers, punctuation), with their spacing.
fn tokens(src: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut cur = String::new();
    for c in src.chars() {
        let word = c.is_alphanumeric() || c == '_' || c == '.';
        if word {
            cur.push(c);
            continue;
        }
        if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
        out.push(c.to_string());
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

const ODD: [&str; 24] = [
    "1e309",
    "-1e308",
    "1e-320",
    "0.0",
    "4294967296",
    "99999999999999999999999",
    "r#x1",
    "r0",
    "in_x",
    "State",
    "gen",
    "u",
    "x1",
    "powi(x1, 2147483647)",
    "powi(x1, -2147483648)",
    "sqrt(-1.0)",
    "ln(0.0)",
    "1.0 / 0.0",
    "é",
    "\u{202e}",
    "/*",
    "\"",
    "'a",
    "#[doc = 1]",
];

#[derive(Debug, Clone)]
enum Mutation {
    DeleteToken(usize),
    DuplicateToken(usize),
    SwapTokens(usize, usize),
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    Insert(usize, usize),
    Nest(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::DeleteToken),
        any::<usize>().prop_map(Mutation::DuplicateToken),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapTokens(a, b)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (any::<usize>(), 0..ODD.len()).prop_map(|(a, k)| Mutation::Insert(a, k)),
        (any::<usize>(), prop_oneof![1usize..80, 60usize..5000]).prop_map(|(a, n)| Mutation::Nest(a, n)),
    ]
}

fn apply(src: &str, muts: &[Mutation]) -> String {
    let mut toks = tokens(src);
    for m in muts {
        let n = toks.len().max(1);
        match *m {
            Mutation::DeleteToken(i) if !toks.is_empty() => {
                toks.remove(i % n);
            }
            Mutation::DuplicateToken(i) if !toks.is_empty() => {
                let t = toks[i % n].clone();
                toks.insert(i % n, t);
            }
            Mutation::SwapTokens(a, b) if !toks.is_empty() => toks.swap(a % n, b % n),
            Mutation::Insert(i, k) => toks.insert(i % (toks.len() + 1), ODD[k].to_string()),
            Mutation::Nest(i, depth) => {
                // A word wrapped in `depth` parentheses, calls or minus signs.
                let at = i % (toks.len() + 1);
                let (open, close) = [("(", ")"), ("sin(", ")"), ("-", "")][depth % 3];
                toks.insert(at, format!("{}x1{}", open.repeat(depth), close.repeat(depth)));
            }
            Mutation::DeleteLine(_) | Mutation::DuplicateLine(_) | Mutation::SwapLines(..) => {
                let text = toks.concat();
                let mut lines: Vec<&str> = text.lines().collect();
                let l = lines.len().max(1);
                match *m {
                    Mutation::DeleteLine(i) if !lines.is_empty() => {
                        lines.remove(i % l);
                    }
                    Mutation::DuplicateLine(i) if !lines.is_empty() => {
                        let x = lines[i % l];
                        lines.insert(i % l, x);
                    }
                    Mutation::SwapLines(a, b) if !lines.is_empty() => lines.swap(a % l, b % l),
                    _ => {}
                }
                toks = tokens(&lines.join("\n"));
            }
            _ => {}
        }
    }
    toks.concat()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_give_code_or_a_located_error(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        check(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn mutated_model_files_give_code_or_a_located_error(
        k in 0usize..64,
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let srcs = sources();
        let (_, src) = &srcs[k % srcs.len()];
        check(&apply(src, &muts));
    }
}
