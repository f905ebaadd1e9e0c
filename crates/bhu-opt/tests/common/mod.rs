//! Shared test helpers.

pub use bhu_opt::utility::testing::synthetic_table;
