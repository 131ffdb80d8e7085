//! End-to-end survey on `scenarios/smoke.toml` through the real programs: the sim binary re-executes itself
//! as the onboard and the ground (separate processes on loopback UDP, signing on), with 10 % packet loss and
//! a jittery, reordering link. The same survey runs twice: uninterrupted, and with the ground killed
//! (SIGKILL) and restarted mid-survey. Both must give every span within bounds, the same sags, and the
//! onboard must end with nothing unacknowledged.
//!
//! To fit CI (debug build, two shared cores) the camera runs at half resolution (`camera.scale = 0.5`:
//! 1920 × 1080, focal length and principal point halved) and the onboard uses the fp32 segmenter, which tract
//! runs about 6× faster than the int8 file (`models/notes.md`); the programs and the protocol are unchanged.
//!
//! The test builds the `sagscope-sim` binary of the current profile first (the survey needs a program to
//! re-execute), so the first run includes that link step.

use std::path::{Path, PathBuf};
use std::process::Command;

use sagscope_sim::survey::runner::{SurveyOptions, SurveyOutcome, run_survey};
use sagscope_sim::survey::table::accuracy;

fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_path_buf()
}

fn sim_binary() -> PathBuf {
    let root = workspace_root();
    let status = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args(["build", "-p", "sagscope-sim", "--bin", "sagscope-sim"])
        .status()
        .expect("running cargo build");
    assert!(status.success(), "building sagscope-sim failed");
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let exe = target
        .join("debug")
        .join(format!("sagscope-sim{}", std::env::consts::EXE_SUFFIX));
    assert!(exe.exists(), "{} missing", exe.display());
    exe
}

fn survey(exe: &Path, out: PathBuf, restart: Option<usize>) -> SurveyOutcome {
    let root = workspace_root();
    let opts = SurveyOptions {
        scenario: root.join("scenarios/smoke.toml"),
        out,
        seed: Some(11),
        sets: vec![
            "link.loss=0.1".into(),
            "link.latency_ms=20.0".into(),
            "link.jitter_ms=10.0".into(),
            "link.reorder=0.05".into(),
            "camera.scale=0.5".into(),
        ],
        model: root.join("models/spacer-seg-fp32.onnx"),
        exe: exe.to_path_buf(),
        restart_ground_at_frame: restart,
        progress: false,
    };
    run_survey(&opts).expect("survey")
}

/// Largest |error| of a span's sag, %. Measured 2026-12-13 (session 5: the survey's ground cuts detections
/// scoring under 0.8; both runs identical): span 1 −1.47 %, span 2 +0.55 %, 2 spacers each (session 4 at 0.7:
/// +4.86 % and +2.31 %, 1 and 2 spacers; replays of seeds 11 and 12 at 0.7 gave up to 3.0 %). With two
/// spacers per span the fit leans on the ledger's attachment heights; the paper-scenario target is ±0.5 %.
const MAX_ABS_ERROR_PCT: f64 = 4.0;
/// Largest mean |error| over the spans, m (measured 0.028 m; session 4: 0.098 m).
const MAX_MEAN_ABS_ERROR_M: f64 = 0.08;

#[test]
fn smoke_survey_with_loss_and_a_ground_restart() {
    let exe = sim_binary();
    let dir = tempfile::tempdir().unwrap();
    let plain = survey(&exe, dir.path().join("plain"), None);
    let restarted = survey(&exe, dir.path().join("restarted"), Some(plain.frames / 2));

    for (name, run) in [("uninterrupted", &plain), ("restarted", &restarted)] {
        println!(
            "{name}: {} frames in {:.1} s\n{}",
            run.frames,
            run.wall_s,
            sagscope_sim::survey::table::format_table(&run.spans)
        );
    }
    for (name, run) in [("uninterrupted", &plain), ("restarted", &restarted)] {
        let report = run.onboard_report.as_ref().expect("onboard REPORT line");
        assert_eq!(
            report["unacked"], 0,
            "{name}: onboard left unacknowledged messages: {report}"
        );
        // The link did lose packets: the onboard had to send some again.
        assert!(
            report["retransmissions"].as_u64().unwrap_or(0) > 0,
            "{name}: no retransmission on a 10 % loss link: {report}"
        );
        let acc = accuracy(&run.spans, 2);
        assert_eq!(acc.n_missing, 0, "{name}: spans missing: {:?}", run.spans);
        for r in &run.spans {
            let pct = r.error_pct.expect("error_pct");
            assert!(
                pct.abs() < MAX_ABS_ERROR_PCT,
                "{name}: span {} phase {} error {pct:.2} %",
                r.span,
                r.phase
            );
        }
        assert!(
            acc.mean_abs_error_m < MAX_MEAN_ABS_ERROR_M,
            "{name}: mean |error| {} m",
            acc.mean_abs_error_m
        );
    }
    // The onboard's side must be the same in both runs for the sags to be: the frames, their poses (the
    // telemetry crosses loopback UDP, which can drop datagrams on a starved reader) and the detections.
    // A difference here is a timing effect of the machine, not of the restart.
    let (ra, rb) = (
        plain.onboard_report.as_ref().unwrap(),
        restarted.onboard_report.as_ref().unwrap(),
    );
    for key in [
        "frames",
        "keyframes_posed",
        "poseless",
        "detections",
        "telemetry_samples",
    ] {
        assert!(ra[key].is_u64(), "the onboard REPORT has no {key}: {ra}");
        assert_eq!(
            ra[key], rb[key],
            "onboard {key} differs between the runs (not the restart): {ra} vs {rb}"
        );
    }
    // The restart changes nothing: same keyframes stored, same solution.
    assert_eq!(plain.spans.len(), restarted.spans.len());
    for (a, b) in plain.spans.iter().zip(&restarted.spans) {
        assert_eq!((a.span, &a.phase), (b.span, &b.phase));
        let (sa, sb) = (a.sag_m.unwrap(), b.sag_m.unwrap());
        assert!(
            (sa - sb).abs() < 1e-3,
            "span {}: {sa} vs {sb} after the restart",
            a.span
        );
        assert_eq!(a.n_spacers, b.n_spacers);
    }
    // And the adjusted camera poses of the reports are the same keyframes, within a millimetre.
    let poses = |run: &str| -> Vec<Vec<f64>> {
        let text =
            std::fs::read_to_string(dir.path().join(run).join("poses.csv")).expect("poses.csv");
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some(sagscope_companion::report::poses::HEADER)
        );
        lines
            .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
            .collect()
    };
    let (pa, pb) = (poses("plain"), poses("restarted"));
    assert!(!pa.is_empty());
    assert_eq!(pa.len(), pb.len());
    for (a, b) in pa.iter().zip(&pb) {
        assert_eq!(a[..3], b[..3], "the same keyframe");
        assert!(
            a[3..6]
                .iter()
                .zip(&b[3..6])
                .all(|(x, y)| (x - y).abs() <= 1e-3),
            "{a:?} vs {b:?}"
        );
    }
}
