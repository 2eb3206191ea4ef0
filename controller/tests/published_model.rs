//! The paper's model file is the published model (law.md eq. 10), which the hand-written parts
//! describe; an edit of the model file fails here first, saying what else needs the same edit.

use controller::models::{ehs_coulomb::EhsCoulomb, ehs_reordered::EhsReordered, second_order::SecondOrder};
use controller::reference::describes;

#[test]
fn the_paper_model_file_is_the_published_model() {
    if let Err(e) = describes::<controller::Ehs>() {
        panic!("{e}");
    }
    describes::<EhsReordered>().expect("a reordering is the same model");
    // The frozen copy whose types the hand-written code uses.
    describes::<controller::models::published::EhsPublished>().expect("the frozen copy is the published model");
}

#[test]
fn an_edited_model_is_named_with_what_needs_the_same_edit() {
    let e = describes::<EhsCoulomb>().unwrap_err();
    assert!(e.starts_with("controller/tests/fixtures/ehs_coulomb.model no longer is the published model"), "{e}");
    assert!(e.contains("controller/src/reference.rs") && e.contains("dx2/dt"), "{e}");
    let e = describes::<SecondOrder>().unwrap_err();
    assert!(e.ends_with("its names differ"), "{e}");
}
