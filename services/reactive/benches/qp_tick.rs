//! One `qp` tick with 3 obstacles near the arm (the issue's target: p99 <= 100 us).
//!
//! ```text
//! cargo bench -p zenarm-reactive --bench qp_tick
//! ```

fn main() {}
