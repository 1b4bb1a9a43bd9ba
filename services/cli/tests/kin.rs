//! `zenarm kin` driven as a user drives it: the real binary, arguments, stdin and stdout.

use std::io::Write;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

const READY: [&str; 7] = ["0", "-0.785", "0", "-2.356", "0", "1.571", "0.785"];

fn zenarm(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("zenarm runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write stdin");
    child.wait_with_output().expect("zenarm exits")
}

fn reference() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../model/tests/data/panda_fk_reference.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("reference")).expect("json")
}

fn assert_matches_reference(output: &Value, config: &Value) {
    let links = output["links"].as_object().expect("links");
    assert_eq!(links.len(), 8, "panda_link1..panda_link8");
    for (name, pose) in config["links_fp64"].as_object().expect("links") {
        let got = &links[name];
        for k in 0..3 {
            let e = got["position"][k].as_f64().expect("x") - pose["pos"][k].as_f64().expect("x");
            assert!(e.abs() < 1e-9, "{name} position[{k}] off by {e}");
        }
        // q and -q are the same rotation.
        let dot: f64 = (0..4)
            .map(|k| {
                got["quaternion_xyzw"][k].as_f64().expect("q")
                    * pose["quat_xyzw"][k].as_f64().expect("q")
            })
            .sum();
        assert!(
            (dot.abs() - 1.0).abs() < 1e-9,
            "{name} orientation differs (|dot| = {dot})"
        );
    }
    let jacobian = output["jacobian"].as_array().expect("jacobian");
    assert_eq!(jacobian.len(), 6);
    for (r, row) in config["jacobian_flange_fp64"]
        .as_array()
        .expect("rows")
        .iter()
        .enumerate()
    {
        assert_eq!(jacobian[r].as_array().expect("row").len(), 7);
        for c in 0..7 {
            let e = jacobian[r][c].as_f64().expect("x") - row[c].as_f64().expect("x");
            assert!(e.abs() < 1e-9, "J[{r}][{c}] off by {e}");
        }
    }
}

#[test]
fn fk_prints_the_documented_json_for_the_ready_pose() {
    let out = zenarm(&["kin", "fk"], "");
    assert_eq!(
        out.status.code(),
        Some(2),
        "no joint values is a usage error"
    );
    let reference = reference();
    let ready = &reference["configs"][1];
    assert_eq!(ready["name"], "ready");
    let out = zenarm(&[&["kin", "fk"][..], &READY[..]].concat(), "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf8");
    assert_eq!(text.lines().count(), 1, "one JSON object on one line");
    let json: Value = serde_json::from_str(&text).expect("valid JSON");
    let keys: Vec<&String> = json["links"].as_object().expect("links").keys().collect();
    assert_eq!(keys.first().map(|s| s.as_str()), Some("panda_link1"));
    assert_matches_reference(&json, ready);
}

#[test]
fn fk_batch_answers_every_reference_configuration_line_by_line() {
    let reference = reference();
    let configs = reference["configs"].as_array().expect("configs");
    let input: String = configs.iter().map(|c| format!("{}\n", c["q"])).collect();
    let out = zenarm(&["kin", "fk", "--batch"], &input);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf8");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), configs.len());
    for (line, config) in lines.iter().zip(configs) {
        assert_matches_reference(&serde_json::from_str(line).expect("JSON line"), config);
    }
}

#[test]
fn fk_batch_reports_bad_lines_in_place_and_fails_at_the_end() {
    let input =
        "[0,0,0,-1.5,0,1.5,0]\n[1,2]\nnot json\n[0,0,0,-1.5,0,1.5,1e999]\n[0,0,0,-1,0,1,0]\n";
    let out = zenarm(&["kin", "fk", "--batch"], input);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8(out.stdout).expect("utf8");
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON"))
        .collect();
    assert_eq!(lines.len(), 5, "one output line per input line");
    assert!(lines[0]["links"].is_object() && lines[4]["links"].is_object());
    for (i, line) in lines[1..4].iter().enumerate() {
        let error = line["error"].as_str().expect("error line");
        assert!(error.starts_with(&format!("line {}", i + 2)), "{error}");
    }
}

#[test]
fn bad_arguments_are_usage_errors_not_panics() {
    for args in [
        &["kin", "fk", "0", "1"][..],
        &["kin", "fk", "0", "0", "0", "0", "0", "0", "x"],
        &["kin", "fk", "0", "0", "0", "0", "0", "0", "nan"],
        &["kin", "ik", "0.4", "0.1"],
        &["kin", "ik", "0.4", "0.1", "inf"],
        &["kin", "ik", "0.4", "0.1", "0.5", "--from", "0", "1"],
        &["kin", "frobnicate"],
    ] {
        let out = zenarm(args, "");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("error"), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn ik_solves_a_reachable_point_and_reports_an_unreachable_one() {
    let out = zenarm(&["kin", "ik", "0.45", "-0.1", "0.4"], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let q: Vec<String> = json["q"]
        .as_array()
        .expect("q")
        .iter()
        .map(|v| v.to_string())
        .collect();
    assert!(json["position_error_m"].as_f64().expect("residual") <= 1e-6);
    // Check the answer with the tool's own forward kinematics.
    let fk = zenarm(
        &[
            &["kin", "fk"][..],
            &q.iter().map(String::as_str).collect::<Vec<_>>()[..],
        ]
        .concat(),
        "",
    );
    let fk: Value = serde_json::from_slice(&fk.stdout).expect("JSON");
    let p = &fk["links"]["panda_link8"]["position"];
    let target = [0.45, -0.1, 0.4];
    for k in 0..3 {
        assert!((p[k].as_f64().expect("x") - target[k]).abs() < 1e-6);
    }

    let out = zenarm(&["kin", "ik", "1.5", "0", "0.3"], "");
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("did not converge") && stderr.contains("residual"),
        "{stderr}"
    );
}

#[test]
fn another_robot_is_selected_with_urdf() {
    let dir = std::env::temp_dir().join(format!("zenarm-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let urdf = dir.join("two_link.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="two"><link name="base"/><link name="arm"/><link name="tip"/>
        <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
          <axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
        <joint name="elbow" type="fixed"><parent link="arm"/><child link="tip"/>
          <origin xyz="0.5 0 0"/></joint></robot>"#,
    )
    .expect("write");
    let path = urdf.to_str().expect("utf8 path");
    let out = zenarm(&["--urdf", path, "kin", "fk", "1.5707963267948966"], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let p = &json["links"]["tip"]["position"];
    assert!(
        p[0].as_f64().expect("x").abs() < 1e-12 && (p[1].as_f64().expect("y") - 0.5).abs() < 1e-12
    );
    let out = zenarm(&["--urdf", path, "kin", "ik", "0", "-0.5", "0"], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = zenarm(&["--urdf", "/nonexistent.urdf", "kin", "fk", "0"], "");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.urdf"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn plan_report_problem_writes_one_flat_json_object() -> anyhow::Result<()> {
    let out_file = std::env::temp_dir().join(format!("zenarm-plan-{}.json", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args([
            "plan",
            "--report-problem",
            "--objective",
            "default",
            "--obstacle-on-path",
            "--json",
        ])
        .arg(&out_file)
        .output()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let written: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out_file)?)?;
    std::fs::remove_file(&out_file).ok();
    assert_eq!(printed, written);
    for key in [
        "status",
        "iterations",
        "solve_ms",
        "report_cost",
        "safety_distance_m",
        "min_clearance_m",
        "joint_limit_violations",
        "velocity_limit_violations",
        "acceleration_limit_violations",
        "tracking_max_m",
        "tracking_rms_m",
        "tracking_errors_m",
        "cost_history",
    ] {
        assert!(printed.get(key).is_some(), "missing {key}: {printed}");
    }
    assert!(
        printed["min_clearance_m"].as_f64().unwrap_or(0.0) >= 0.05 - 1e-4,
        "{printed}"
    );
    for key in [
        "joint_limit_violations",
        "velocity_limit_violations",
        "acceleration_limit_violations",
    ] {
        assert_eq!(printed[key], 0, "{key}: {printed}");
    }
    assert_eq!(
        printed["tracking_errors_m"].as_array().map(Vec::len),
        Some(15)
    );
    // Anything but the report's problem is refused as a usage error.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .arg("plan")
        .output()?;
    assert_eq!(out.status.code(), Some(2));
    Ok(())
}
