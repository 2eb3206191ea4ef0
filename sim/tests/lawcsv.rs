//! `ehs law`: the CSV front end of the compiled generated law.

use controller::Ehs;
use sim::lawcsv::{LawCsvError, input_columns};

fn run(i: impl std::io::Read, o: impl std::io::Write) -> Result<usize, LawCsvError> {
    sim::lawcsv::run::<Ehs>(i, o)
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
    let x = controller::State { x1: ROW[0], x2: ROW[1], x3: ROW[2], x4: ROW[3] };
    let th = controller::Params { wa: ROW[4], wb: ROW[5], wc: ROW[6], pa: ROW[7], pb: ROW[8], pc: ROW[9] };
    let k = controller::Known { ra: ROW[10], rb: ROW[11], Ps: ROW[12], a: ROW[13] };
    let g = controller::Gains { rho1: ROW[14], rho2: ROW[15], rho3: ROW[16], rho4: ROW[17] };
    let r = controller::Reference { r0: ROW[18], r1: ROW[19], r2: ROW[20], r3: ROW[21], r4: ROW[22] };
    let ev = controller::evaluate::<controller::Ehs>(&x, &th, &k, &g, &r);
    let u: f64 = cells[7].parse().unwrap();
    assert_eq!(u, ev.out.u, "17 significant digits round-trip exactly");
    assert_eq!(cells[7].split('e').next().unwrap().replace(['-', '.'], "").len(), 17);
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
