//! The `codegen` binary: `stats` prints the op counts; `eval` matches the interpreter; errors exit 2.

use std::process::Command;

fn codegen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_codegen"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("runs")
}

#[test]
fn stats_of_the_paper_model_meet_the_budget() {
    let out = codegen(&["stats", "../controller/models/ehs.model"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let get = |k: &str| -> usize {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}: ")))
            .unwrap_or_else(|| panic!("{k} in {text}"))
            .parse()
            .unwrap()
    };
    assert!(get("ops") <= 130, "{text}");
    assert!(get("divisions") <= 8, "{text}");
    assert_eq!(get("sqrt"), 1, "{text}");
    assert!(get("transcendental") <= 2, "{text}");
    let path: u32 = text
        .lines()
        .find_map(|l| l.strip_prefix("critical-path: "))
        .and_then(|l| l.split(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(path <= 150, "{text}");
    assert!(text.lines().any(|l| l == "sweep: late-by-partials"), "{text}");
}

#[test]
fn eval_matches_the_interpreter_and_errors_name_the_column() {
    let dir = std::env::temp_dir().join(format!("codegen-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("points.csv");
    std::fs::write(&input, "q,w,k,c,m,rho1,rho2,r0,r1,r2\n0.3,-1.0,2.0,0.5,1.5,3.0,4.0,0.1,0.2,-0.3\n").unwrap();
    let out = codegen(&["eval", "../controller/models/second_order.model", "--input", input.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cells: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!((header.last(), cells.last()), (Some(&"status"), Some(&"ok")));
    let vals: Vec<f64> = cells[..cells.len() - 1].iter().map(|v| v.parse().unwrap()).collect();
    let u = vals[header.iter().position(|h| *h == "u").unwrap()];
    // Second-order closed form: e1 = q − r0, α1 = r1 − ρ1 e1, e2 = w − α1,
    // m·u = α̇1 + k sin q + c w − e1 − ρ2 e2 (ρ2/ρ1·b1·e1 with b1 = 1), α̇1 = r2 − ρ1 (w − r1).
    let (q, w, k, c, m, r1g, r2g, r0, r1, r2) = (0.3f64, -1.0, 2.0, 0.5, 1.5, 3.0, 4.0, 0.1, 0.2, -0.3);
    let e1 = q - r0;
    let e2 = w - (r1 - r1g * e1);
    let ad1 = r2 - r1g * (w - r1);
    let expect = (ad1 + k * q.sin() + c * w - r2g / r1g * e1 - r2g * e2) / m;
    assert!((u - expect).abs() <= 1e-12 * expect.abs(), "{u} vs {expect}");

    std::fs::write(&input, "q,w,k,m,rho1,rho2,r0,r1,r2\n0,0,0,1,1,1,0,0,0\n").unwrap();
    let out = codegen(&["eval", "../controller/models/second_order.model", "--input", input.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing column `c`"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_model_exits_2_with_location() {
    let out = codegen(&["stats", "tests/fixtures/malformed/xor.model"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("xor.model:") && err.contains("XOR"), "{err}");
}
