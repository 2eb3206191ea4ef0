//! A fixed workload for instruction counts (`valgrind --tool=callgrind`), steadier than wall
//! clock on a shared machine: `paper-adaptive` for the given simulated seconds (default 1), or
//! with `steps N` that many control steps on a recorded trajectory.
//!
//! ```sh
//! cargo build --release -p sim --example sim_speed
//! valgrind --tool=callgrind --toggle-collect='sim::run::run*' target/release/examples/sim_speed 1
//! ```

use controller::{Ehs, Vector};
use sim::scenario::Scenario;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled scenario");
    if args.first().map(String::as_str) == Some("steps") {
        let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10_000);
        let mut short = sc.clone();
        short.duration = 0.5;
        let run = sim::run::run(&short, |_| {}).expect("warm-up run");
        let ys: Vec<controller::State> = run.samples.iter().map(|s| controller::State::from_fn(|i| s.x[i])).collect();
        let sine = sim::signals::Sine::paper();
        let refs: Vec<controller::Reference> = run.samples.iter().map(|s| sine.at(s.t)).collect();
        let mut ctrl = sim::run::build_controller(&sc).expect("controller");
        let mut acc = 0.0;
        let t = std::time::Instant::now();
        for k in 0..n {
            let i = k % ys.len();
            acc += control_step(&mut ctrl, &ys[i], &refs[i]);
        }
        let el = t.elapsed();
        println!("{acc}: {n} control steps in {el:?}, {:.1} ns a step", el.as_secs_f64() * 1e9 / n as f64);
    } else {
        let secs: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(1.0);
        let mut one = sc.clone();
        one.duration = secs;
        let t = std::time::Instant::now();
        let run = sim::run::run(&one, |_| {}).expect("run");
        println!("{} samples in {:?}", run.samples.len(), t.elapsed());
    }
}

#[inline(never)]
fn control_step(ctrl: &mut controller::step::Controller<Ehs>, y: &controller::State, r: &controller::Reference) -> f64 {
    ctrl.step(y, r).u
}
