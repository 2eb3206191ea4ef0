//! The compiled law of a model whose sqrt, ln and division the simplifier removed
//! (`tests/fixtures/domain_guards.model`: powi(sqrt(q), 2) = q, ln(w) − ln(w) = 0, q/q = 1)
//! still reports where the model, as written, is undefined: `domain_ok` false and the checked
//! API's status `sqrt-domain`, where before it computed a finite law with `ok`.

use controller::models::domain_guards::{DomainGuards, Gains, Known, Params, Reference, State};
use controller::{LawStatus, evaluate};

fn status(q: f64, w: f64) -> (LawStatus, bool) {
    let e = evaluate::<DomainGuards>(
        &State { q, w },
        &Params { k: 1.5 },
        &Known { m: 2.0 },
        &Gains { rho1: 3.0, rho2: 4.0 },
        &Reference { r0: 0.1, r1: 0.2, r2: 0.3 },
    );
    (e.status, e.out.domain_ok)
}

#[test]
fn the_emitted_law_checks_the_conditions_simplification_removed() {
    assert_eq!(status(2.0, 1.0), (LawStatus::Ok, true));
    assert_eq!(status(-1.0, 1.0), (LawStatus::SqrtDomain, false), "sqrt(q), q < 0");
    assert_eq!(status(0.0, 1.0), (LawStatus::SqrtDomain, false), "q / q at q = 0");
    assert_eq!(status(2.0, -1.0), (LawStatus::SqrtDomain, false), "ln(w), w < 0");
    assert_eq!(status(2.0, 0.0), (LawStatus::SqrtDomain, false), "ln(w) at w = 0");
}
