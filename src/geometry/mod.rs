//! Box conventions and geometry (see `shared/spec/data-and-metrics.md` §1).

mod box3;

pub use box3::Box3;
