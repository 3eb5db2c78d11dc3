//! Checks on the repository rather than the code's behaviour, one test
//! binary: cargo's own checks (the library alone, clippy, rustdoc with
//! `missing_docs`) and the `docs/` citations. Each module was its own test
//! crate (tests/README.md).

mod cargo_checks;
mod docs_links;
