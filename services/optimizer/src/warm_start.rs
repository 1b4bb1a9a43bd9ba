//! A warm start moved onto a start off the previous plan, shared by the MPC and the
//! hybrid planner: the previous plan at the new knots, shifted by the start's offset
//! from it, the offset fading to nothing over [`FADE_KNOTS`] knots. Warm-started from the
//! previous plan itself, knot 1 of an arm pushed or knocked off it lay beyond the trust
//! region's reach of every knot 1 the fixed start's acceleration rows allow: every
//! subproblem was infeasible and the re-plan failed.

/// Knots over which the start's offset fades back to the previous plan.
pub(crate) const FADE_KNOTS: usize = 10;

/// The start's offset from the previous plan's position at the start's time.
pub(crate) fn offset(start: &[f64], on_plan: &[f64]) -> Vec<f64> {
    start.iter().zip(on_plan).map(|(a, b)| a - b).collect()
}

/// Moves `q`, the previous plan at knot `k`, by the share of `offset` it keeps there.
pub(crate) fn move_by_fading(q: &mut [f64], offset: &[f64], k: usize) {
    let fade = fade_in(k, FADE_KNOTS);
    for (v, o) in q.iter_mut().zip(offset) {
        *v += fade * o;
    }
}

/// The share of the offset a warm start keeps at knot `k`: 1 at the start, 0 from knot
/// `n` on, a half cosine between (no step in velocity at either end).
fn fade_in(k: usize, n: usize) -> f64 {
    if k >= n {
        0.0
    } else {
        0.5 * (1.0 + (std::f64::consts::PI * k as f64 / n as f64).cos())
    }
}
