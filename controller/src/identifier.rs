//! Recursive-least-squares identifier (in progress).
