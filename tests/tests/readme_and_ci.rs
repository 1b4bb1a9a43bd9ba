//! The README's quick start and `.ci/run` must not drift apart: CI runs exactly the test
//! command the README gives a new user, and also runs the README's main job.

use zenarm_tests::{commands_under_heading, read_repo_file, repo_root};

#[test]
fn the_quick_start_has_two_commands_and_ci_runs_both() {
    let readme = read_repo_file("README.md").expect("README.md");
    let commands = commands_under_heading(&readme, "## Quick start");
    assert_eq!(
        commands.len(),
        2,
        "the quick start is exactly two commands: {commands:?}"
    );
    let (main_job, test_command) = (&commands[0], &commands[1]);
    let ci = read_repo_file(".ci/run").expect(".ci/run");
    let ci_lines: Vec<&str> = ci.lines().map(str::trim).collect();
    assert!(
        ci_lines.contains(&test_command.as_str()),
        ".ci/run must run the README's test command `{test_command}` verbatim"
    );
    // The main job runs in CI too, verbatim (its output checked), from the same build
    // as the tests: one profile, so a cold CI builds the workspace once.
    assert!(
        ci.contains(main_job.as_str()),
        ".ci/run must run the main job `{main_job}` verbatim"
    );
    assert!(
        !main_job.contains("--release") && !test_command.contains("--release"),
        "the main job and the tests share one profile"
    );
}

#[test]
fn the_top_level_layout_is_in_place() {
    for path in [
        "Cargo.toml",
        "services",
        "messages",
        "config",
        "assets",
        "tests",
        "docker",
        "README.md",
        ".ci/run",
        "BENCHMARKS.md",
        "assets/panda/panda.urdf",
        "assets/panda/panda.limits.toml",
        "config/zenarm.toml",
        "messages/README.md",
    ] {
        assert!(repo_root().join(path).exists(), "{path} is missing");
    }
}

#[test]
fn heading_parser_takes_the_block_under_its_heading_only() {
    let md =
        "# x\n```\nnot this\n```\n## Quick start\ntext\n```sh\na b   # one\nc\n```\n```\nd\n```\n";
    assert_eq!(commands_under_heading(md, "## Quick start"), ["a b", "c"]);
    assert!(commands_under_heading(md, "## Missing").is_empty());
}
