//! Regressions found by the fuzz targets (`fuzz/`), one test per finding.
//!
//! `scenario_shapes_beyond_the_wire_limit_are_refused` (scenario target's wire check,
//! after the sim_core target's finding): a scenario obstacle of any finite size > 0
//! validated, so a scenario with a 1e200 m sphere loaded and its run sent the sim an
//! obstacle that crashed it (now one the wire refuses). Scenario sizes are bounded as the
//! wire's are: at most `MAX_SHAPE_SIZE_M` (1000 m).

use std::path::Path;

use zenarm_config::scenario::{MAX_SHAPE_SIZE_M, Scenario, ScenarioError};

fn scenario(shape: &str) -> String {
    format!(
        r#"
name = "big"
duration_s = 1.0
start = [0.0]
safety_distance_m = 0.0
[task]
kind = "hold"
p = [0.3, 0.0, 0.5]
[[obstacles]]
id = "o"
shape = {shape}
motion = {{ kind = "static", position = [0.5, 0.0, 0.2] }}
"#
    )
}

#[test]
fn scenario_shapes_beyond_the_wire_limit_are_refused() {
    assert_eq!(MAX_SHAPE_SIZE_M, 1000.0);
    let path = Path::new("big.toml");
    for shape in [
        r#"{ kind = "sphere", radius_m = 1e200 }"#,
        r#"{ kind = "box", size_m = [0.1, 1000.5, 0.1] }"#,
        r#"{ kind = "capsule", radius_m = 0.1, length_m = 2e3 }"#,
        r#"{ kind = "cylinder", radius_m = 1e300, length_m = 0.1 }"#,
        r#"{ kind = "compound", parts = [{ shape = { kind = "sphere", radius_m = 1e200 }, offset = [0.0, 0.0, 0.0] }] }"#,
    ] {
        let err = Scenario::from_toml_str(&scenario(shape), path).unwrap_err();
        assert!(
            matches!(&err, ScenarioError::Invalid { field, .. } if field.starts_with("obstacles[0].shape")),
            "{shape}: {err}"
        );
    }
    let at_limit = scenario(r#"{ kind = "sphere", radius_m = 1000.0 }"#);
    assert!(Scenario::from_toml_str(&at_limit, path).is_ok());
}
