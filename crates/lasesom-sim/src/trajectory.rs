//! Continuous manipulation of the foam bar at a fixed frame rate: gripper
//! keyframes drawn from the class boxes, visited in a template order (e.g. line →
//! arch pos. → S neg. → arch pos. → line, the paper's teleoperation), held and
//! interpolated smoothly in two overlapping stages (turn, then push; unload, then
//! turn: see [`staged`]), every frame an equilibrium continued from the previous one.
//!
//! **Labels** are the class of the gripper state ([`crate::bar::classify_grip`]) of
//! each frame — the driving phase, not a classifier of the shape — so frames in
//! the middle of a transition take the label of the region the grippers are in.

use crate::bar::{
    chain_rod, check_bar, classify_grip, continue_to, count, drop_markers, mode_matches,
    neutral_bar, observe, ramp_from_straight, record, BarConfig, GripState, Rejection, BAR_CLASSES,
};
use crate::geom;
use crate::newton::minimize;
use crate::rod::Rod;
use crate::{seed_for, GenerationReport, SimError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the trajectory set.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct TrajectoryConfig {
    /// Rod, markers, noise, rig pose, class boxes and thresholds, solver (its `counts`,
    /// `samples_per_chain` and `walk_step` are not used).
    pub bar: BarConfig,
    /// Total frames over all episodes.
    pub frames: usize,
    /// Number of episodes.
    pub episodes: usize,
    /// Frame rate (frames per second).
    pub fps: f64,
    /// Class sequences (indices into [`BAR_CLASSES`]); episode `e` follows template `e % len`.
    pub templates: Vec<Vec<usize>>,
    /// Seed.
    pub seed: u64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            bar: BarConfig::default(),
            frames: 1300,
            episodes: 5,
            fps: 30.0,
            templates: vec![
                vec![0, 1, 4, 1, 0],
                vec![0, 1, 5, 1, 0],
                vec![0, 2, 3, 2, 0],
                vec![0, 1, 4, 1, 3, 1, 0],
                vec![0, 1, 6, 1, 0],
            ],
            seed: 2,
        }
    }
}

/// The generated trajectories.
#[derive(Clone, Debug)]
pub struct TrajectorySet {
    /// Observed markers per frame (one rig pose per episode, noise per frame).
    pub shapes: Vec<Vec<[f64; 3]>>,
    /// Clean markers per frame (rig frame).
    pub clean: Vec<Vec<[f64; 3]>>,
    /// Class of the gripper state per frame.
    pub labels: Vec<usize>,
    /// Episode id per frame.
    pub episode: Vec<usize>,
    /// Time since the episode start (s).
    pub time: Vec<f64>,
    /// Gripper state per frame.
    pub grip: Vec<GripState>,
    /// Class names.
    pub classes: Vec<String>,
    /// What the generator did.
    pub report: GenerationReport,
}

struct Episode {
    clean: Vec<Vec<[f64; 3]>>,
    observed: Vec<Vec<[f64; 3]>>,
    grip: Vec<GripState>,
    report: GenerationReport,
}

fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Share of a move in which the leading stage runs alone (and the lagging one
/// alone at the end); the two overlap in the middle.
const STAGE_LEAD: f64 = 0.4;

/// The gripper state a fraction `u ∈ [0, 1]` through the move from `a` to `b`, as
/// an operator drives it: a move that pushes (compression grows) turns the
/// grippers first (pitches, twist) and pushes after, so the bar buckles the way
/// the target class bends it; a move that releases unloads first and turns
/// after. The offsets and yaw of gripper B move evenly. (Moving every parameter
/// together buckles a bar pushed before it is pitched downwards under gravity,
/// where it stays by hysteresis: a whole "arch pos." phase arching down.)
fn staged(a: &GripState, b: &GripState, u: f64) -> GripState {
    let lead = smoothstep((u / (1.0 - STAGE_LEAD)).min(1.0));
    let lag = smoothstep(((u - STAGE_LEAD) / (1.0 - STAGE_LEAD)).max(0.0));
    let (turn, push) = if b.compression > a.compression {
        (lead, lag)
    } else {
        (lag, lead)
    };
    let even = a.lerp(b, smoothstep(u));
    GripState {
        compression: a.compression + push * (b.compression - a.compression),
        arch_tilt: a.arch_tilt + turn * (b.arch_tilt - a.arch_tilt),
        s_tilt: a.s_tilt + turn * (b.s_tilt - a.s_tilt),
        twist: a.twist + turn * (b.twist - a.twist),
        ..even
    }
}

/// The gripper state of every frame of an episode through `keys`.
fn schedule(keys: &[GripState], frames: usize, rng: &mut ChaCha8Rng) -> Vec<GripState> {
    // segments: hold k, move k→k+1, ..., hold last
    let mut weights = Vec::new();
    for k in 0..keys.len() {
        weights.push((k, None, rng.random_range(0.5..1.0)));
        if k + 1 < keys.len() {
            weights.push((k, Some(k + 1), rng.random_range(1.2..2.0)));
        }
    }
    let total: f64 = weights.iter().map(|w| w.2).sum();
    let mut out = Vec::with_capacity(frames);
    let mut acc = 0.0;
    for &(a, b, w) in &weights {
        let start = (acc / total * frames as f64).round() as usize;
        acc += w;
        let end = (acc / total * frames as f64).round() as usize;
        let len = end.saturating_sub(start);
        for i in 0..len {
            let s = match b {
                None => keys[a],
                Some(b) => staged(&keys[a], &keys[b], (i as f64 + 1.0) / len as f64),
            };
            out.push(s);
        }
    }
    out.truncate(frames);
    while out.len() < frames {
        out.push(*keys.last().expect("keys"));
    }
    out
}

/// Moves `rod` through the grip states of `plan` (it starts held in `plan[0]`),
/// checking each frame's equilibrium and recording it into `rep` and its clean
/// and observed markers into `ep`; stops at the first rejected frame.
///
/// `rngs` are the marker noise and marker dropout streams; the rig pose is drawn
/// from `pose_seed` afresh for every frame (the same pose throughout).
fn play_plan(
    rod: &mut Rod,
    plan: &[GripState],
    bar: &BarConfig,
    pose_seed: u64,
    rngs: &mut (&mut ChaCha8Rng, &mut ChaCha8Rng),
    rep: &mut GenerationReport,
    ep: &mut Episode,
) -> Result<(), Rejection> {
    let mut prev = plan[0];
    for s in plan {
        rep.attempts += 1;
        step_to(rod, &prev, s, bar, rep)?;
        let clean = rod.markers_on(bar.markers, bar.marker_face);
        let mut prng = ChaCha8Rng::seed_from_u64(pose_seed);
        let posed = observe(
            &clean,
            bar.rig_rotation,
            bar.rig_translation,
            0.0,
            &mut prng,
        );
        let mut noisy = observe(&posed, 0.0, 0.0, bar.noise_std, rngs.0);
        drop_markers(&mut noisy, bar.dropout, rngs.1);
        ep.clean.push(clean);
        ep.observed.push(noisy);
        ep.grip.push(*s);
        prev = *s;
    }
    Ok(())
}

/// One frame's equilibrium: continues `rod` from grip `prev` to `s` and checks
/// it (residual, stability, self-contact, length), recording it into `rep`.
fn step_to(
    rod: &mut Rod,
    prev: &GripState,
    s: &GripState,
    bar: &BarConfig,
    rep: &mut GenerationReport,
) -> Result<(), Rejection> {
    let Some(st) = continue_to(rod, prev, s, &bar.newton) else {
        return Err(Rejection::NotConverged);
    };
    let r = if st.iterations == 0 && !st.last.converged {
        minimize(rod, &bar.newton)
    } else {
        st.last
    };
    rep.newton_iterations += st.iterations as u64;
    let (clear, len_err) = check_bar(rod, &r, None)?;
    record(rep, &r, clear, len_err);
    let label = classify_grip(s, &bar.thresholds);
    rep.ambiguous += u64::from(!mode_matches(rod, label));
    Ok(())
}

fn run_episode(
    cfg: &TrajectoryConfig,
    template: &[usize],
    frames: usize,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Episode, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut drop_rng = ChaCha8Rng::seed_from_u64(seed_for(seed, &[9]));
    let bar = &cfg.bar;
    let mut rep = GenerationReport::new();
    for _try in 0..20 {
        let keys: Vec<GripState> = template
            .iter()
            .map(|&c| bar.regions[c].sample_state(&mut rng))
            .collect();
        let plan = schedule(&keys, frames, &mut rng);
        let rod_params = chain_rod(bar, &mut rng);
        let mut rod = neutral_bar(&rod_params);
        let Some(_) = ramp_from_straight(&mut rod, &plan[0], &bar.newton) else {
            count(&mut rep, Rejection::NotConverged);
            continue;
        };
        // one rig pose per episode: draw it by observing the origin without noise
        let pose_seed = rng.random::<u64>();
        let mut ep = Episode {
            clean: Vec::new(),
            observed: Vec::new(),
            grip: Vec::new(),
            report: GenerationReport::new(),
        };
        let mut rngs = (&mut rng, &mut drop_rng);
        match play_plan(
            &mut rod, &plan, bar, pose_seed, &mut rngs, &mut rep, &mut ep,
        ) {
            Ok(()) => {
                progress(frames as u64);
                ep.report = rep;
                return Ok(ep);
            }
            Err(why) => {
                count(&mut rep, why);
                rep.chain_restarts += 1;
                rep.samples = 0;
            }
        }
    }
    Err(SimError::Generation(format!(
        "trajectory episode with template {template:?} failed 20 times; last report {rep:?}"
    )))
}

/// Generates the trajectory set: `episodes` episodes of about `frames / episodes`
/// frames each at `fps`, run in parallel, each seeded from `(seed, episode)`. An
/// episode whose frame fails a check (residual, stability, self-contact, length) is
/// re-drawn with new keyframes and counted in the report.
///
/// `progress` receives the frame count of each finished episode.
///
/// # Errors
/// [`SimError::Config`] for bad settings, [`SimError::Generation`] when an episode
/// keeps failing.
pub fn generate_trajectories(
    cfg: &TrajectoryConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<TrajectorySet, SimError> {
    cfg.bar.validate()?;
    if cfg.episodes == 0 || cfg.frames < cfg.episodes {
        return Err(SimError::Config(format!(
            "trajectory needs episodes >= 1 and frames >= episodes, got {} frames, {} episodes",
            cfg.frames, cfg.episodes
        )));
    }
    if !(cfg.fps > 0.0) {
        return Err(SimError::Config(format!(
            "trajectory.fps must be positive, got {}",
            cfg.fps
        )));
    }
    if cfg.templates.is_empty()
        || cfg
            .templates
            .iter()
            .any(|t| t.is_empty() || t.iter().any(|&c| c >= BAR_CLASSES.len()))
    {
        return Err(SimError::Config(format!(
            "trajectory.templates must be non-empty lists of class indices < {}",
            BAR_CLASSES.len()
        )));
    }
    let t0 = std::time::Instant::now();
    let base = cfg.frames / cfg.episodes;
    let extra = cfg.frames % cfg.episodes;
    let eps: Vec<Result<Episode, SimError>> = (0..cfg.episodes)
        .into_par_iter()
        .map(|e| {
            let n = base + usize::from(e < extra);
            run_episode(
                cfg,
                &cfg.templates[e % cfg.templates.len()],
                n,
                seed_for(cfg.seed, &[2, e as u64]),
                progress,
            )
        })
        .collect();
    let mut set = TrajectorySet {
        shapes: Vec::new(),
        clean: Vec::new(),
        labels: Vec::new(),
        episode: Vec::new(),
        time: Vec::new(),
        grip: Vec::new(),
        classes: BAR_CLASSES.iter().map(|s| s.to_string()).collect(),
        report: GenerationReport::new(),
    };
    for (e, ep) in eps.into_iter().enumerate() {
        let ep = ep?;
        set.report.merge(&ep.report);
        for (i, ((o, c), g)) in ep
            .observed
            .into_iter()
            .zip(ep.clean)
            .zip(ep.grip)
            .enumerate()
        {
            set.labels.push(classify_grip(&g, &cfg.bar.thresholds));
            set.shapes.push(o);
            set.clean.push(c);
            set.grip.push(g);
            set.episode.push(e);
            set.time.push(i as f64 / cfg.fps);
        }
    }
    let _ = geom::QUAT_ID;
    set.report.elapsed_s = t0.elapsed().as_secs_f64();
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(compression: f64, arch_tilt: f64, lateral: f64) -> GripState {
        GripState {
            compression,
            arch_tilt,
            lateral,
            ..GripState::default()
        }
    }

    #[test]
    fn staged_moves_turn_before_pushing_and_unload_before_turning() {
        let (line, arch) = (state(0.0, 0.0, 0.0), state(0.2, 0.2, 0.01));
        for (a, b) in [(line, arch), (arch, line)] {
            assert_eq!(staged(&a, &b, 0.0), a);
            assert_eq!(staged(&a, &b, 1.0), b);
        }
        // pushing: the pitch is under way before the compression starts
        let early = staged(&line, &arch, STAGE_LEAD);
        assert_eq!(early.compression, 0.0);
        assert!(early.arch_tilt > 0.1, "{early:?}");
        let late = staged(&line, &arch, 1.0 - STAGE_LEAD);
        assert_eq!(late.arch_tilt, 0.2);
        assert!(late.compression > 0.0 && late.compression < 0.2);
        // releasing: the compression goes first, the pitch stays until it has
        let early = staged(&arch, &line, STAGE_LEAD);
        assert_eq!(early.arch_tilt, 0.2);
        assert!(early.compression < 0.1, "{early:?}");
        // offsets move evenly
        assert!((staged(&line, &arch, 0.5).lateral - 0.005).abs() < 1e-15);
    }
}
