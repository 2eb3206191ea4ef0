//! `ehs law`: the CSV front end of the compiled generated law.

use controller::{Ehs, Vector};
use sim::lawcsv::{LawCsvError, input_columns};

/// The paper model's input and output columns.
fn input_cols() -> Vec<&'static str> {
    input_columns::<Ehs>()
}

fn run(i: impl std::io::Read + Send, o: impl std::io::Write) -> Result<usize, LawCsvError> {
    sim::lawcsv::run::<Ehs>(i, o).map(|s| s.rows)
}

const ROW: [f64; 23] = [
    0.1, 5.0, 10.0, 0.01, 30.0, 2.0, 2.0, 4.63e5, 14.0, 420.0, 50.0, 1.325, 70.0, 1e4, 50.0, 150.0, 2000.0, 1.5e-4,
    0.0, 25.0, -3.0, -990.0, 100.0,
];

fn csv(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = header.join(",") + "\n";
    for r in rows {
        s += &(r.join(",") + "\n");
    }
    s
}

#[test]
fn rows_match_the_checked_api_in_any_column_order() {
    // Reverse the column order: columns are found by name.
    let header: Vec<&str> = input_columns::<Ehs>().iter().rev().copied().collect();
    let row: Vec<String> = ROW.iter().rev().map(|v| v.to_string()).collect();
    let mut bad = row.clone();
    bad[header.iter().position(|h| *h == "x3").unwrap()] = "1e9".into(); // far outside sqrt domain
    let text = csv(&header, &[row, bad]);
    let mut out = Vec::new();
    assert_eq!(run(text.as_bytes(), &mut out).unwrap(), 2);
    let out = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "alpha1,alpha2,alpha3,e1,e2,e3,e4,u,D,status");
    let cells: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(cells[9], "ok");
    // The row in the published model's frozen types, carried over by name (a name added to
    // `models/ehs.model` then fails the comparison, not this file's build).
    use controller::models::published as p;
    let x: controller::State = p::State { x1: ROW[0], x2: ROW[1], x3: ROW[2], x4: ROW[3] }.to();
    let th: controller::Params =
        p::Params { wa: ROW[4], wb: ROW[5], wc: ROW[6], pa: ROW[7], pb: ROW[8], pc: ROW[9] }.to();
    let k: controller::Known = p::Known { ra: ROW[10], rb: ROW[11], Ps: ROW[12], a: ROW[13] }.to();
    let g: controller::Gains = p::Gains { rho1: ROW[14], rho2: ROW[15], rho3: ROW[16], rho4: ROW[17] }.to();
    let r: controller::Reference =
        p::Reference { r0: ROW[18], r1: ROW[19], r2: ROW[20], r3: ROW[21], r4: ROW[22] }.to();
    let ev = controller::evaluate::<controller::Ehs>(&x, &th, &k, &g, &r);
    let u: f64 = cells[7].parse().unwrap();
    assert_eq!(u.to_bits(), ev.out.u.to_bits(), "shortest round-trip text parses back exactly");
    assert_eq!(cells[7], format!("{:?}", ev.out.u), "and is the shortest such text");
    assert!(lines[2].ends_with(",sqrt-domain"), "{}", lines[2]);
}

#[test]
fn missing_column_and_bad_number_are_named() {
    let header: Vec<&str> = input_columns::<Ehs>().iter().filter(|c| **c != "rho3").copied().collect();
    let row: Vec<String> = ROW.iter().take(header.len()).map(|v| v.to_string()).collect();
    let err = run(csv(&header, &[row]).as_bytes(), Vec::new()).unwrap_err();
    assert!(matches!(err, LawCsvError::MissingColumn("rho3")), "{err}");
    assert_eq!(err.to_string(), "missing column `rho3`");

    let mut rows: Vec<Vec<String>> = vec![ROW.iter().map(|v| v.to_string()).collect(); 3];
    rows[1][13] = "1e4x".into();
    let err = run(csv(&input_columns::<Ehs>(), &rows).as_bytes(), Vec::new()).unwrap_err();
    assert_eq!(err.to_string(), "row 2, column `a`: `1e4x` is not a number");
}

#[test]
fn nan_input_is_a_status_not_a_parse_error() {
    let mut row: Vec<String> = ROW.iter().map(|v| v.to_string()).collect();
    row[1] = "NaN".into();
    let mut out = Vec::new();
    run(csv(&input_columns::<Ehs>(), &[row]).as_bytes(), &mut out).unwrap();
    assert!(String::from_utf8(out).unwrap().lines().nth(1).unwrap().ends_with(",non-finite-input"));
}

/// A writer whose reader has gone (`ehs law … | head`).
struct ClosedPipe;
impl std::io::Write for ClosedPipe {
    fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
        Err(std::io::ErrorKind::BrokenPipe.into())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_closed_output_is_reported_as_closed_not_as_an_input_error() {
    let text = csv(&input_columns::<Ehs>(), &[ROW.iter().map(|v| v.to_string()).collect()]);
    assert!(matches!(run(text.as_bytes(), ClosedPipe), Err(LawCsvError::Closed)));
}

/// `ehs law` as it was before `rowcsv` (csv::StringRecord, `{:.16e}`): the oracle for values
/// and error messages.
fn old_run(input: &[u8]) -> Result<String, String> {
    let mut rd = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(input);
    let headers = rd.headers().map_err(|e| format!("malformed CSV: {e}"))?.clone();
    let mut idx = [0usize; 23];
    let cols = input_cols();
    for (k, name) in cols.iter().enumerate() {
        idx[k] = headers.iter().position(|h| h == *name).ok_or(format!("missing column `{name}`"))?;
    }
    let mut out = sim::lawcsv::output_columns::<Ehs>().join(",") + "\n";
    for (r, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| format!("malformed CSV: row {}: {e}", r + 1))?;
        let mut v = [0.0f64; 23];
        for k in 0..23 {
            let cell = rec.get(idx[k]).unwrap_or("");
            v[k] = cell
                .parse::<f64>()
                .map_err(|_| format!("row {}, column `{}`: `{cell}` is not a number", r + 1, cols[k]))?;
        }
        use controller::models::published as p;
        let x: controller::State = p::State { x1: v[0], x2: v[1], x3: v[2], x4: v[3] }.to();
        let th: controller::Params = p::Params { wa: v[4], wb: v[5], wc: v[6], pa: v[7], pb: v[8], pc: v[9] }.to();
        let k: controller::Known = p::Known { ra: v[10], rb: v[11], Ps: v[12], a: v[13] }.to();
        let g: controller::Gains = p::Gains { rho1: v[14], rho2: v[15], rho3: v[16], rho4: v[17] }.to();
        let re: controller::Reference = p::Reference { r0: v[18], r1: v[19], r2: v[20], r3: v[21], r4: v[22] }.to();
        let ev = controller::evaluate::<Ehs>(&x, &th, &k, &g, &re);
        let o = ev.out;
        let nums = [o.alpha[0], o.alpha[1], o.alpha[2], o.e[0], o.e[1], o.e[2], o.e[3], o.u, o.d];
        let cells: Vec<String> = nums.iter().map(|x| format!("{x:.16e}")).collect();
        out += &format!("{},{}\n", cells.join(","), ev.status.as_str());
    }
    Ok(out)
}

fn new_run(input: &[u8]) -> Result<String, String> {
    let mut out = Vec::new();
    run(input, &mut out).map_err(|e| e.to_string())?;
    Ok(String::from_utf8(out).unwrap())
}

/// Rows scattered around ROW (shuffled columns, an extra one), with every status represented:
/// out-of-domain x3, NaN and infinite inputs, wa = 0, subnormal and huge values.
fn random_rows(n: usize, seed: u64) -> String {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..23).collect();
    order.reverse();
    order.swap(3, 17);
    let cols = input_cols();
    let mut text = order.iter().map(|&k| cols[k]).collect::<Vec<_>>().join(",") + ",note\n";
    for i in 0..n {
        let mut row: Vec<f64> =
            ROW.iter().map(|v| v * rng.random_range(0.5..1.5) + rng.random_range(-1.0..1.0)).collect();
        match i % 50 {
            0 => row[2] = 1e9,
            1 => row[rng.random_range(0..23)] = f64::NAN,
            2 => row[rng.random_range(0..23)] = f64::NEG_INFINITY,
            3 => row[4] = 0.0,
            4 => row[rng.random_range(0..23)] = 5e-324,
            5 => row[rng.random_range(0..23)] *= 1e300,
            6 => row[11] = 0.0,
            _ => {}
        }
        let cells: Vec<String> = order.iter().map(|&k| format!("{:e}", row[k])).collect();
        text += &format!("{},row{i}\n", cells.join(", "));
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
        assert_eq!(o.last(), n.last(), "status of row {r}");
        for (c, (a, b)) in o.iter().zip(&n).take(o.len() - 1).enumerate() {
            let (a, b): (f64, f64) = (a.parse().unwrap(), b.parse().unwrap());
            // NaN prints as `NaN` in both (its sign and payload never made it to the text).
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "row {r} col {c}: {a:e} vs {b:e}");
        }
    }
}

#[test]
fn output_values_are_bit_identical_to_the_17_digit_format() {
    let text = random_rows(5000, 7);
    let (old, new) = (old_run(text.as_bytes()).unwrap(), new_run(text.as_bytes()).unwrap());
    let statuses: std::collections::BTreeSet<&str> =
        new.lines().skip(1).map(|l| l.rsplit(',').next().unwrap()).collect();
    assert_eq!(statuses.len(), 5, "every status is exercised: {statuses:?}");
    assert_same_values(&old, &new);
    assert!(new.len() < old.len(), "shortest text is shorter");
}

#[test]
fn error_messages_are_those_of_the_old_reader() {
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
    let cases: Vec<Vec<u8>> = vec![
        Vec::new(),                                               // empty: missing the first column
        (lines[0].to_string() + "\n").into_bytes(),               // header only: no rows
        with(0, &lines[0].replace("rho3", "rho 3")).into_bytes(), // missing column
        with(2, &row(5, " 1.5x ")).into_bytes(),                  // bad number, trimmed text
        with(2, &row(5, "")).into_bytes(),                        // empty cell
        with(2, &row(5, "\u{a0}2.5\u{2003}")).into_bytes(),       // Unicode whitespace is trimmed
        with(2, &row(23, "caf\u{e9}")).into_bytes(),              // non-ASCII in an ignored cell
        with(2, &cells[..20].join(",")).into_bytes(),             // too few fields
        with(2, &(lines[2].to_string() + ",extra")).into_bytes(), // too many fields
        with(0, &lines[0].replace("note", " note ")).replace(" x1", " x1 ").into_bytes(), // padded names
        {
            let mut b = with(2, &row(23, "@@")).into_bytes();
            let at = b.windows(2).position(|w| w == b"@@").unwrap();
            b[at] = 0xff; // invalid UTF-8 in an ignored cell: the whole row is rejected
            b
        },
        {
            let mut b = with(0, &lines[0].replace("note", "n@te")).into_bytes();
            let at = b.iter().position(|&c| c == b'@').unwrap();
            b[at] = 0xc3; // invalid UTF-8 in the header
            b
        },
    ];
    for (i, case) in cases.iter().enumerate() {
        let (old, new) = (old_run(case), new_run(case));
        match (&old, &new) {
            (Ok(o), Ok(n)) => assert_same_values(o, n),
            _ => assert_eq!(old, new, "case {i}"),
        }
    }
}

#[test]
fn a_duplicate_column_is_an_error_naming_it() {
    let mut header: Vec<&str> = input_cols();
    header.push("rho2");
    let mut row: Vec<String> = ROW.iter().map(|v| v.to_string()).collect();
    row.push("1".into());
    let err = run(csv(&header, &[row]).as_bytes(), Vec::new()).unwrap_err();
    assert!(matches!(err, LawCsvError::DuplicateColumn { column: "rho2", fields: (16, 24) }), "{err:?}");
    assert_eq!(err.to_string(), "column `rho2` appears twice in the header (fields 16 and 24)");
}

#[test]
fn input_columns_are_the_generated_name_tables() {
    use controller::{Gains, Known, Params, State};
    let mut expect: Vec<String> = [&State::NAMES[..], &Params::NAMES, &Known::NAMES, &Gains::NAMES]
        .concat()
        .iter()
        .map(|s| s.to_string())
        .collect();
    expect.extend((0..=State::NAMES.len()).map(|i| format!("r{i}")));
    assert_eq!(input_cols().iter().map(|s| s.to_string()).collect::<Vec<_>>(), expect);
}
