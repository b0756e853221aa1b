//! What the two binaries share: the process set-up (thread pool, decoder
//! engine), the error report (the whole cause chain, then a hint naming the
//! flag that addresses it), and the flag parsers both take. No pipeline logic:
//! every job is one call into the `lasesom` application API.

use lasesom::{Engine, Error};
use lasesom_models::ModelError;
use lasesom_planning::PlanningError;
use std::process::ExitCode;

/// Parses `--engine native|burn`.
///
/// # Errors
/// The models crate's message for another value.
pub fn parse_engine(s: &str) -> Result<Engine, String> {
    s.parse().map_err(|e: ModelError| e.to_string())
}

/// The flag that addresses an error, for the user of a binary (library errors
/// state facts; which flag to change is the front end's business).
pub fn hint(e: &anyhow::Error) -> Option<String> {
    let app = e.downcast_ref::<Error>()?;
    if let Some(m) = app.find::<ModelError>() {
        return match m {
            ModelError::Diverged { .. } => {
                Some("lower the learning rate (--lr) or check the data for extreme values".into())
            }
            ModelError::WeightsDiverged { .. } => Some("lower the learning rate (--lr)".into()),
            _ => None,
        };
    }
    match app.find::<PlanningError>() {
        Some(PlanningError::Disconnected {
            connecting_k: Some(k),
            ..
        }) => Some(format!("rerun with --k {k} or --k auto")),
        _ => None,
    }
}

/// Sets up the process (rayon pool with the main thread inside, the decoder
/// engine), runs `run`, and reports a failure on stderr: `error: ` and the
/// cause chain, then a `hint: ` line where one applies. Exit code 1 on failure.
pub fn main_with<C>(
    cli: C,
    threads: Option<usize>,
    engine: Engine,
    run: fn(C) -> anyhow::Result<()>,
) -> ExitCode {
    lasesom::init_thread_pool(threads);
    lasesom_models::set_default_engine(engine);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", chain_text(&e));
            if let Some(h) = hint(&e) {
                eprintln!("hint: {h}");
            }
            ExitCode::FAILURE
        }
    }
}

/// The cause chain as `outer: cause: …`, where a layer whose message already
/// ends with its cause's (the lower crates' errors show their source) does not
/// repeat it.
pub fn chain_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for c in e.chain() {
        let s = c.to_string();
        if out.ends_with(&s) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&s);
    }
    out
}
