//! The Lyapunov monitor on the paper bench: it flags the ×10 load step within milliseconds,
//! clears once the identifier has re-converged, and never flags a steady run, noise-free or with
//! the bench's sensor noise.

use controller::Ehs;
use sim::scenario::Scenario;

#[test]
fn the_load_step_is_flagged_at_once_and_cleared_after_reconvergence() {
    let sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled");
    let ts = sc.step_time.expect("load step");
    let res = sim::run::run(&sc, |_| {}).expect("run");
    let iv = &res.stats.monitor_intervals;
    assert_eq!(iv.len(), 1, "one flagged interval, the step: {iv:?}");
    let (start, end) = iv[0];
    assert!(start >= ts && start - ts <= 0.01, "flagged {:.1} ms after the step", 1e3 * (start - ts));
    assert!(end - ts <= 0.1, "cleared {:.1} ms after the step", 1e3 * (end - ts));
}

fn steady(noisy: bool, seed: u64) -> u64 {
    let noise = if noisy {
        format!("[noise]\nsigma = {{ x1 = 1.0e-4, x2 = 0.05, x3 = 0.05, x4 = 2.65e-5 }}\nseed = {seed}\n")
    } else {
        String::new()
    };
    let text = format!(
        "name = \"steady\"\ndescription = \"no load step\"\nduration = 20.0\n[load]\nkind = \"steps\"\npoints = []\n\
         [dither]\nseed = {}\n{noise}",
        seed + 100
    );
    let sc = Scenario::<Ehs>::from_toml_str(&text, "steady.toml", None).expect("scenario");
    sim::run::run(&sc, |_| {}).expect("run").stats.monitor_flagged
}

#[test]
fn steady_runs_never_flag() {
    for seed in [1, 2] {
        assert_eq!(steady(false, seed), 0, "noise-free, seed {seed}");
        assert_eq!(steady(true, seed), 0, "sensor noise, seed {seed}");
    }
}
