//! `zenarm`: the one command users meet: the launcher (`up`, `router`), the obstacle
//! and watch clients, scenarios and the demo, planning, recording, replay and the live
//! view, and kinematics queries.
//!
//! Thin by design: parse the command line, hand it to the library, turn errors into a
//! message on stderr and an exit code (2 for usage errors, 1 for failures).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = zenarm_cli::Cli::parse();
    match zenarm_cli::run(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            match error.downcast_ref::<zenarm_cli::UsageError>() {
                Some(_) => ExitCode::from(2),
                None => ExitCode::FAILURE,
            }
        }
    }
}
