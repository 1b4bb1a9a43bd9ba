//! What the hybrid planner's core tests share.

use zenarm_config::RobotConfig;
use zenarm_config::optimizer::HybridConfig;
use zenarm_optimizer::HybridSettings;

/// A short, cheap plan: 1.2 s in knots 0.1 s apart, one warm iteration, five cold ones;
/// the re-plan period as given; the default posture pull towards the default home.
pub fn short_plan_settings(replan_period_s: f64) -> HybridSettings {
    HybridSettings::from_config(
        &HybridConfig {
            horizon_s: 1.2,
            knot_dt_s: 0.1,
            iterations: 1,
            cold_iterations: 5,
            lead_s: 0.1,
            replan_period_s,
            min_remaining_s: 0.5,
            deviation_threshold_m: 0.02,
            slow_obstacle_m_s: 0.1,
            fast_obstacle_travel_m: 0.1,
            safety_distance_m: 0.05,
            follow_plan_within_rad: 0.02,
            posture_weight: HybridConfig::default().posture_weight,
            ..HybridConfig::default()
        },
        &RobotConfig::default().home,
    )
}
