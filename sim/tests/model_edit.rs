//! A model edit flows through by name: `controller/tests/fixtures/second_order_plus.model` is
//! `second_order.model` plus one estimated parameter, `bias`, that no hand-written code names.
//! It must appear in the generated types, the `ehs law` columns, the timeseries columns, the
//! report and the figures, through the same generic code the paper model uses.

use controller::models::second_order_plus::{Params, SecondOrderPlus};
use sim::record::Layout;
use sim::scenario::Scenario;

/// A complete scenario (this model has no bench file, so it gives every value itself).
const SCENARIO: &str = r#"
name = "second-order-plus"
description = "the fixture with a bias, fixed estimates"
duration = 1.0
[params]
k = 2.0
c = 0.5
bias = 0.3
[known]
m = 1.5
[sim]
sample_time = 1.0e-3
output_interval = 1.0e-2
start_on_reference = true
max_step_halvings = 4
[factors.bias]
kind = "steps"
points = [[0.5, 2.0]]
[noise]
seed = 1
[reference]
kind = "sine"
amplitude = 0.5
frequency = 1.0
phase = 0.0
offset = 0.0
[dither]
enabled = false
rms = 0.0
omega = 300.0
seed = 2
[controller]
mode = "fixed"
gains = { rho1 = 20.0, rho2 = 40.0 }
estimate_factors = { bias = 0.5 }
u_min = -100.0
u_max = 100.0
[identifier]
p0 = 5000.0
lambda = 0.99
svf_omega = 500.0
initial_factors = { k = 1.0, c = 1.0, bias = 1.0 }
projection_min = 0.1
projection_max = 30.0
"#;

#[test]
fn a_new_estimated_parameter_reaches_every_table_and_figure_by_name() {
    assert_eq!(Params::NAMES, ["k", "c", "bias"]);
    assert_eq!(Params::DOCS[2], "constant load torque over inertia [rad/s²]", "the model file's doc");
    assert!(sim::lawcsv::input_columns::<SecondOrderPlus>().contains(&"bias"));

    let sc = Scenario::<SecondOrderPlus>::from_toml_str(SCENARIO, "plus.toml", None).expect("scenario");
    assert_eq!(sc.nominal.bias, 0.3);
    assert_eq!(sc.controller.estimates.bias, 0.15, "estimate_factors by name");
    assert_eq!(sc.step_time, Some(0.5), "the schedule on `bias` is the run's step");
    let res = sim::run::run(&sc, |_| {}).expect("run");
    assert_eq!(res.layout, Layout::of::<SecondOrderPlus>());
    let cols = res.layout.columns();
    for c in ["t", "q", "w", "x1d", "e1", "u", "k_hat", "c_hat", "bias_hat", "k", "c", "bias", "u_law", "d"] {
        assert!(cols.iter().any(|x| x == c), "timeseries column `{c}` missing from {cols:?}");
    }
    let last = res.samples.last().expect("samples");
    let bias = res.layout.params.iter().position(|p| p == "bias").expect("bias");
    assert_eq!(last.truth[bias], 0.6, "the truth schedule acted on `bias` by name");

    let dir = std::env::temp_dir().join(format!("model-edit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let csv = dir.join("timeseries.csv");
    sim::record::write_csv(&csv, &res.layout, &res.samples).expect("write");
    let header = std::fs::read_to_string(&csv).expect("read").lines().next().unwrap_or_default().to_string();
    assert_eq!(header, "t,q,w,x1d,e1,u,k_hat,c_hat,bias_hat,k,c,bias,u_law,d,monitor,mismatch");
    let back = sim::record::read_csv(&csv, &res.layout).expect("read back");
    assert_eq!(back, res.samples);

    let report =
        sim::report::Report::compute(&res.layout, &res.samples, res.step_time, &Default::default()).expect("report");
    let names: Vec<&str> = report.convergence_time.0.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["k", "c", "bias"]);
    let json = serde_json::to_string(&report).expect("json");
    assert!(json.contains("\"bias\""), "{json}");
    let table = sim::report::table(&[("plus", &report)]);
    assert!(table.contains("bias into ±5 % before step"), "{table}");
    assert!(table.contains("all 3 into"), "{table}");

    let figs = sim::plot::write_figures(&dir, "plus", &res.layout, &res.samples, res.step_time).expect("figures");
    assert!(!figs.is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_name_the_model_lacks_is_an_error_that_lists_its_names() {
    let bad = SCENARIO.replace("bias = 0.3", "bias = 0.3\nfriction = 1.0");
    let e = Scenario::<SecondOrderPlus>::from_toml_str(&bad, "plus.toml", None).unwrap_err().to_string();
    assert!(e.contains("params.friction") && e.contains("k, c, bias"), "{e}");
    let missing = SCENARIO.replace("bias = 0.3\n", "");
    let e = Scenario::<SecondOrderPlus>::from_toml_str(&missing, "plus.toml", None).unwrap_err().to_string();
    assert!(e.contains("no value for an estimated parameter `bias`"), "{e}");
}
