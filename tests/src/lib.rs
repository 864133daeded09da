//! Integration tests that launch the real xneck processes live in `tests/tests/`.
#![warn(missing_docs)]
