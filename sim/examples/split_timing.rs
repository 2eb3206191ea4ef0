//! Where a simulated second of `paper-adaptive` goes, by wall clock: the closed loop, the same
//! work with the controller fed a recorded trajectory (no dependency between controller and
//! plant), the controller alone, the plant alone (step + measure), and a bare RK4 loop of the
//! same generated plant. Best of 30 runs of 10,000 steps, four rounds (this host changes speed
//! from minute to minute: compare within a round). A diagnostic, not a test; the timings that
//! count are criterion's (`cargo bench --bench sim`).
//!
//! ```sh
//! cargo run --release -p sim --example split_timing
//! ```

use controller::{Ehs, Model, Vector};
use sim::scenario::Scenario;
use std::hint::black_box;
use std::time::Instant;

type State = <Ehs as Model>::State;

fn main() {
    let sc = Scenario::<Ehs>::load("paper-adaptive").expect("bundled scenario");
    let (h, steps) = (sc.sample_time, 10_000usize);
    let new_plant = || sim::plant::Plant::new(&sc.plant, sc.x0, controller::plant_rhs::<Ehs>).expect("plant");
    let new_ctrl = || sim::run::build_controller(&sc).expect("controller");
    let new_ref = || sc.reference_generator().expect("reference");
    // The closed loop; `seen` gets what each side saw at every step.
    let closed_loop = |seen: &mut dyn FnMut(f64, State, <Ehs as Model>::Reference)| {
        let (mut plant, mut ctrl, mut refgen) = (new_plant(), new_ctrl(), new_ref());
        let mut r = <Ehs as Model>::Reference::default();
        for _ in 0..steps {
            refgen.fill(|k, v| r.set(k, v), Ehs::ORDER + 1);
            let y = plant.measure();
            let u = ctrl.step(&y, &r).u;
            seen(u, y, r);
            plant.step(u, h).expect("step");
            refgen.advance(h);
        }
        plant.state()
    };
    let (mut us, mut ys, mut rs) = (Vec::new(), Vec::new(), Vec::new());
    closed_loop(&mut |u, y, r| {
        us.push(u);
        ys.push(y);
        rs.push(r);
    });
    let (th, known) = (sc.nominal, sc.controller.known);
    let rk4 = |x: State, u: f64| {
        let axpy = |x: &State, a: f64, k: &State| State::from_fn(|i| x.get(i) + a * k.get(i));
        let k1 = Ehs::plant(x, th, known, u);
        let k2 = Ehs::plant(axpy(&x, 0.5 * h, &k1), th, known, u);
        let k3 = Ehs::plant(axpy(&x, 0.5 * h, &k2), th, known, u);
        let k4 = Ehs::plant(axpy(&x, h, &k3), th, known, u);
        let w = h / 6.0;
        State::from_fn(|i| x.get(i) + w * (k1.get(i) + 2.0 * k2.get(i) + 2.0 * k3.get(i) + k4.get(i)))
    };
    for round in 0..4 {
        let mut best = [f64::INFINITY; 5];
        for _ in 0..30 {
            let mut time = |slot: usize, f: &mut dyn FnMut()| {
                let t = Instant::now();
                f();
                best[slot] = best[slot].min(t.elapsed().as_secs_f64() * 1e3);
            };
            time(0, &mut || {
                black_box(closed_loop(&mut |_, _, _| {}));
            });
            time(1, &mut || {
                let (mut plant, mut ctrl, mut refgen) = (new_plant(), new_ctrl(), new_ref());
                let mut r = <Ehs as Model>::Reference::default();
                let mut acc = 0.0;
                for n in 0..steps {
                    refgen.fill(|k, v| r.set(k, v), Ehs::ORDER + 1);
                    black_box(plant.measure());
                    acc += ctrl.step(&ys[n], &rs[n]).u;
                    plant.step(us[n], h).expect("step");
                    refgen.advance(h);
                }
                black_box((acc, r));
            });
            time(2, &mut || {
                let mut ctrl = new_ctrl();
                black_box((0..steps).map(|n| ctrl.step(&ys[n], &rs[n]).u).sum::<f64>());
            });
            time(3, &mut || {
                let mut plant = new_plant();
                for &u in &us {
                    plant.step(u, h).expect("step");
                    black_box(plant.measure());
                }
            });
            time(4, &mut || {
                black_box(us.iter().fold(sc.x0, |x, &u| rk4(x, u)));
            });
        }
        println!(
            "round {round}: closed loop {:.3} ms, recorded inputs {:.3}, controller alone {:.3}, plant alone {:.3}, bare RK4 {:.3} (a simulated second each)",
            best[0], best[1], best[2], best[3], best[4]
        );
    }
}
