//! Hand-written reference law (in progress).
