//! `zenarm scenario run A.toml B.toml ... --jobs N`, through the binary: a suite runs on
//! one in-process hub, each scenario on its own robot name, and its metrics are the
//! same as each file's run alone (lockstep: timings aside); one file failing is reported
//! in its place while the others finish; the flags that take one file are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use zenarm_cli::scenario::Metrics;
use zenarm_tests::ScratchDir;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(format!("{name}.toml"))
}

fn zenarm(args: &[&str], files: &[PathBuf]) -> anyhow::Result<Output> {
    Ok(Command::new(env!("CARGO_BIN_EXE_zenarm"))
        .args(["scenario", "run"])
        .args(files)
        .args(args)
        .output()?)
}

/// The metrics of `value` without the wall-clock figures, which differ in any two runs.
fn without_timings(value: Value) -> anyhow::Result<Metrics> {
    Ok(serde_json::from_value::<Metrics>(value)?.without_timings())
}

#[test]
fn a_suite_gives_each_file_the_metrics_of_its_own_run() -> anyhow::Result<()> {
    let dir = ScratchDir::new("issue-17-suite-metrics")?;
    let files = [
        scenario("front-circle-free"),
        scenario("front-circle-static-sphere"),
        scenario("front-circle-sweeping-sphere"),
    ];
    let out_dir = dir.path().join("metrics");
    let out_dir_text = out_dir.to_string_lossy().to_string();
    let suite = zenarm(
        &["--strategy", "qp", "--jobs", "2", "--json", &out_dir_text],
        &files,
    )?;
    assert!(
        suite.status.success(),
        "{}",
        String::from_utf8_lossy(&suite.stderr)
    );
    let printed: Value = serde_json::from_slice(&suite.stdout)?;
    let entries = printed.as_array().expect("an array, one entry per file");
    assert_eq!(entries.len(), files.len());
    for (file, entry) in files.iter().zip(entries) {
        assert_eq!(entry["file"], file.to_string_lossy().as_ref());
        let stem = file.file_stem().expect("stem").to_string_lossy();
        let written: Value = serde_json::from_str(&std::fs::read_to_string(
            out_dir.join(format!("{stem}.qp.json")),
        )?)?;
        assert_eq!(
            written, entry["metrics"],
            "{stem}: the file holds what was printed"
        );
        let alone = zenarm(&["--strategy", "qp"], std::slice::from_ref(file))?;
        assert!(
            alone.status.success(),
            "{}",
            String::from_utf8_lossy(&alone.stderr)
        );
        let alone: Value = serde_json::from_slice(&alone.stdout)?;
        assert_eq!(alone["scenario"], Value::from(stem.as_ref()));
        assert_eq!(
            without_timings(entry["metrics"].clone())?,
            without_timings(alone)?,
            "{stem}: the suite's metrics differ from the file's own run"
        );
    }
    Ok(())
}

#[test]
fn a_failing_file_is_reported_in_its_place_and_the_others_finish() -> anyhow::Result<()> {
    let dir = ScratchDir::new("issue-17-suite-failing")?;
    // The free circle without its [script] (its last section): the script strategy
    // cannot run it.
    let bad = dir.path().join("no-script.toml");
    let text = std::fs::read_to_string(scenario("front-circle-free"))?;
    let cut = text
        .find("\n[script]")
        .expect("the free circle has a [script]");
    std::fs::write(&bad, &text[..cut])?;
    let files = [bad.clone(), scenario("front-circle-free")];
    let out = zenarm(&["--strategy", "script", "--jobs", "2"], &files)?;
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed: Value = serde_json::from_slice(&out.stdout)?;
    let error = printed[0]["error"].as_str().expect("the first run's error");
    assert!(error.contains("no [script]"), "{error}");
    assert!(printed[0].get("metrics").is_none());
    assert_eq!(printed[1]["metrics"]["scenario"], "front-circle-free");
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-script.toml"));
    Ok(())
}

#[test]
fn the_suite_refuses_what_takes_one_file_and_bad_job_counts() -> anyhow::Result<()> {
    let dir = ScratchDir::new("issue-17-suite-refused")?;
    let two = [
        scenario("front-circle-free"),
        scenario("front-circle-pinch"),
    ];
    let record = dir.path().join("run.mcap").to_string_lossy().to_string();
    let plots = dir.path().join("plots").to_string_lossy().to_string();
    let out_dir = dir.path().join("out").to_string_lossy().to_string();
    // The same file twice would write one metrics file twice.
    let twice = [scenario("front-circle-free"), scenario("front-circle-free")];
    for (args, files, says) in [
        (
            vec!["--record", record.as_str()],
            &two,
            "one scenario file at a time",
        ),
        (
            vec!["--plots", plots.as_str()],
            &two,
            "one scenario file at a time",
        ),
        (vec!["--jobs", "0"], &two, "--jobs 0"),
        (vec!["--jobs", "65"], &two, "--jobs 65"),
        (vec!["--json", out_dir.as_str()], &twice, "would both write"),
    ] {
        let out = zenarm(&args, files)?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    assert!(
        !Path::new(&out_dir).exists(),
        "nothing written before the check"
    );
    Ok(())
}
