//! The controller's models are the files of `controller/models/`, found by the build script: the
//! registry lists every one (a file added there needs no hand-written line to be built, named
//! and dispatched by name), and `with_model!` reaches each model type by its `Model::NAME`.

use controller::{Model, Vector};

/// `Model::NAME`, the model's order and its first state: what a generic caller learns.
fn describe<M: Model>() -> (&'static str, usize, &'static str) {
    (M::NAME, M::ORDER, M::State::NAMES[0])
}

#[test]
fn every_model_file_of_the_folder_is_registered() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/models");
    let mut stems: Vec<String> = std::fs::read_dir(dir)
        .expect("models folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "model"))
        .map(|p| p.file_stem().expect("stem").to_string_lossy().to_string())
        .collect();
    stems.sort();
    assert!(stems.len() >= 2, "{stems:?}");
    assert_eq!(controller::models::NAMES, stems.iter().map(String::as_str).collect::<Vec<_>>().as_slice());
}

#[test]
fn with_model_reaches_each_registered_model_by_name() {
    for name in controller::models::NAMES {
        let (got, order, x1) = controller::with_model!(*name, describe()).expect("registered");
        assert_eq!(got, *name);
        assert!(order >= 2, "{name}: order {order}");
        assert!(!x1.is_empty());
    }
    assert_eq!(controller::with_model!("no_such_model", describe()), None);
    // Fixtures are generated but not registered.
    assert_eq!(controller::with_model!("ehs_published", describe()), None);
}
