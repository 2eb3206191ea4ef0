//! What `build.rs` compiled is the reviewed snapshot of each model
//! (`codegen/tests/fixtures/<model>/expected.rs`, kept current by `codegen`'s snapshot test).

#[test]
fn compiled_code_is_the_reviewed_snapshot() {
    let cases = [
        (include_str!(concat!(env!("OUT_DIR"), "/ehs.rs")), "ehs"),
        (include_str!(concat!(env!("OUT_DIR"), "/second_order.rs")), "second_order"),
        (include_str!(concat!(env!("OUT_DIR"), "/third_order.rs")), "third_order"),
        (include_str!(concat!(env!("OUT_DIR"), "/dc_motor.rs")), "dc_motor"),
        (include_str!(concat!(env!("OUT_DIR"), "/ehs_reordered.rs")), "ehs_reordered"),
        (include_str!(concat!(env!("OUT_DIR"), "/second_order_plus.rs")), "second_order_plus"),
        (include_str!(concat!(env!("OUT_DIR"), "/ehs_coulomb.rs")), "ehs_coulomb"),
        (include_str!(concat!(env!("OUT_DIR"), "/coupled.rs")), "coupled"),
        (include_str!(concat!(env!("OUT_DIR"), "/ehs_wa_squared.rs")), "ehs_wa_squared"),
        (include_str!(concat!(env!("OUT_DIR"), "/domain_guards.rs")), "domain_guards"),
        (include_str!(concat!(env!("OUT_DIR"), "/ehs_published.rs")), "ehs_published"),
        (include_str!(concat!(env!("OUT_DIR"), "/no_estimates.rs")), "no_estimates"),
    ];
    for (compiled, name) in cases {
        let path = format!("{}/../codegen/tests/fixtures/{name}/expected.rs", env!("CARGO_MANIFEST_DIR"));
        let snap = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert!(
            snap == compiled,
            "{name}: build.rs output differs from {path}: run UPDATE_SNAPSHOTS=1 cargo test -p codegen --test snapshots"
        );
    }
}
