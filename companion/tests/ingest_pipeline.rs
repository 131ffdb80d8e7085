//! The real solver in the service loop: a seeded synthetic survey (two 380 m spans, two phases, seven
//! spacers each, two passes, centroid σ 0.5 px, biased attitude; `geometry_scene`) is flown as signed
//! keyframe packets, paced, through the live service with the [`PipelineSolver`] (association,
//! triangulation, bundle adjustment, span fit). The published solutions must carry every span × phase
//! with a fitted sag near the true 10 m, and the replay of the recorded capture must give the same spans.
//! The time from each span's last observation (its last keyframe sent) to the first readout that
//! includes it is printed (`--nocapture`) and bounded by the solve interval plus a solve.

#[path = "geometry_scene/mod.rs"]
mod geometry_scene;
#[path = "ingest_common/vehicle.rs"]
mod vehicle;

use std::collections::BTreeMap;
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use geometry_scene::{Scene, SceneParams, generate};
use nalgebra::Vector3;
use sagscope_companion::ingest::pipeline::PipelineSolver;
use sagscope_companion::ingest::solver::SessionSolution;
use sagscope_companion::ledger::TowerLedger;
use sagscope_companion::service::{ServiceConfig, SolutionSink, run};
use sagscope_companion::solve::SolveConfig;
use sagscope_companion::span::SpanConfig;
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use sagscope_protocol::geodesy::Geodetic;
use sagscope_protocol::link::{Link, MemoryLink};
use sagscope_protocol::packets::{Detection, Keyframe, Packet, Pose};
use sagscope_protocol::quantize::PoseAccuracy;
use vehicle::{KEY, Vehicle, header};

const TRUE_SAG_M: f64 = 10.0;
/// Time between two keyframes on the wire (the survey flown ≈ 30× faster than real time).
const KEYFRAME_PERIOD: Duration = Duration::from_millis(10);
const SOLVE_INTERVAL: Duration = Duration::from_millis(1000);

/// Same origin as `vehicle::header`.
fn origin() -> Geodetic {
    Geodetic::new(30.5, 114.3, 20.0).unwrap()
}

fn ledger(scene: &Scene) -> TowerLedger {
    geometry_scene::geodetic_ledger(scene, origin())
}

fn keyframe_packet(kf: &sagscope_companion::solve::Keyframe) -> Packet {
    let pose = Pose::from_domain(
        &kf.centre_m,
        &kf.world_from_camera,
        &PoseAccuracy {
            horizontal_sigma_m: kf.sigma_position_m.x,
            vertical_sigma_m: kf.sigma_position_m.z,
            attitude_sigma_deg: kf.sigma_attitude_rad.x.to_degrees(),
            gnss_fix_type: 6,
        },
    )
    .unwrap();
    let dets: Vec<Detection> = kf
        .detections
        .iter()
        .map(|d| Detection::from_domain(&d.centroid_px, d.score, d.area_px, d.flags).unwrap())
        .collect();
    Packet::Keyframe(Keyframe::new(kf.seq, kf.capture_time_us, Some(pose), &dets).unwrap())
}

/// Index of the last keyframe that sees a true spacer of each span (true spacer positions projected with
/// the true attitude).
fn last_observation(scene: &Scene) -> BTreeMap<u32, usize> {
    let camera = CameraModel::phantom4rtk();
    let mut last = BTreeMap::new();
    for (i, kf) in scene.input.keyframes.iter().enumerate() {
        let q = scene.true_attitudes[i];
        for (span, _, x) in &scene.truth {
            let pc: Vector3<f64> = q.inverse_transform_vector(&(x - kf.centre_m));
            if camera
                .project(&pc)
                .is_some_and(|px| pc.z > 0.0 && camera.contains(px))
            {
                last.insert(*span as u32, i);
            }
        }
    }
    last
}

struct ChannelSink(std_mpsc::Sender<(Instant, SessionSolution)>);

impl SolutionSink for ChannelSink {
    fn publish(&mut self, solution: &SessionSolution) {
        let _ = self.0.send((Instant::now(), solution.clone()));
    }
}

fn pipeline(scene: &Scene) -> PipelineSolver {
    let mut reference = BTreeMap::new();
    for span in 1..=2u32 {
        for phase in ["L", "R"] {
            reference.insert((span, phase.to_owned()), TRUE_SAG_M);
        }
    }
    PipelineSolver {
        ledger: ledger(scene),
        terrain_csv: None,
        reference,
        solve: SolveConfig::default(),
        span: SpanConfig::default(),
        curves: Default::default(),
        settings_json: serde_json::json!({"test": "ingest_pipeline"}),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pipeline_solver_in_the_service_loop_reads_out_every_span() {
    let scene = generate(&SceneParams {
        spans: 2,
        keyframe_spacing_m: 4.75,
        ..SceneParams::small()
    });
    let n_kf = scene.input.keyframes.len();
    let last_obs = last_observation(&scene);
    assert_eq!(last_obs.len(), 2);

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("survey.db");
    let capture = dir.path().join("survey.tlog");
    let carrier = CarrierConfig::signed(255, 190, SigningKey(KEY), 0);
    let mut config = ServiceConfig::new(carrier.clone(), db.clone());
    config.capture = Some(capture.clone());
    config.solve_interval = SOLVE_INTERVAL;
    let (ground_end, air) = MemoryLink::pair();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (sink_tx, sink_rx) = std_mpsc::channel();
    let service = tokio::spawn(run(
        config,
        ground_end,
        Some(Box::new(pipeline(&scene))),
        Some(Box::new(ChannelSink(sink_tx))),
        async {
            let _ = stop_rx.await;
        },
    ));

    let mut v = Vehicle::new(31, 1);
    v.push(&header(4242, 31));
    let start = Instant::now();
    let mut sent_at = Vec::with_capacity(n_kf);
    let mut next = 0usize;
    let mut buf = vec![0u8; 65536];
    while start.elapsed() < Duration::from_secs(60) {
        if next < n_kf && start.elapsed() >= KEYFRAME_PERIOD * next as u32 {
            v.push(&keyframe_packet(&scene.input.keyframes[next]));
            sent_at.push(Instant::now());
            next += 1;
        }
        let now_us = start.elapsed().as_micros() as u64;
        for frame in v.transmit(now_us) {
            air.send(&frame).await.unwrap();
        }
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(2), air.recv(&mut buf)).await
        {
            v.feedback(&buf[..n], start.elapsed().as_micros() as u64);
        }
        if next == n_kf && v.sender.is_idle() {
            break;
        }
    }
    assert!(v.sender.is_idle(), "survey not acknowledged");
    // Let the worker publish the solve of the complete survey, then stop.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut published: Vec<(Instant, SessionSolution)> = Vec::new();
    while Instant::now() < deadline {
        if let Ok(p) = sink_rx.recv_timeout(Duration::from_millis(100)) {
            let complete = p.1.n_keyframes as usize == n_kf;
            published.push(p);
            if complete {
                break;
            }
        }
    }
    stop_tx.send(()).unwrap();
    let report = service.await.unwrap().unwrap();
    published.extend(sink_rx.try_iter());
    assert_eq!(report.ingest.committed, n_kf as u64 + 1);

    let last = &published.last().expect("solutions published").1;
    assert_eq!(last.n_keyframes as usize, n_kf);
    let spans = &last.outcome.spans;
    println!(
        "{} solutions published, {} failures; final summary {}",
        published.len(),
        report.solve_failures,
        last.outcome.summary
    );
    for s in spans {
        println!(
            "span {} phase {}: sag {:?} m (true {TRUE_SAG_M}), sigma {:?}, {} spacers, {}",
            s.span, s.phase, s.sag_m, s.sigma_m, s.n_spacers, s.status
        );
    }
    let keys: Vec<(u32, &str)> = spans.iter().map(|s| (s.span, s.phase.as_str())).collect();
    assert_eq!(keys, [(1, "L"), (1, "R"), (2, "L"), (2, "R")]);
    for s in spans {
        assert_eq!(s.status, "ok", "span {} {}", s.span, s.phase);
        assert_eq!(s.n_spacers, 7, "span {} {}", s.span, s.phase);
        let sag = s.sag_m.expect("a sag");
        assert!(
            (sag - TRUE_SAG_M).abs() < 0.1,
            "span {} {}: sag {sag}",
            s.span,
            s.phase
        );
        assert_eq!(s.true_sag_m, Some(TRUE_SAG_M));
    }

    // The adjusted poses (the reports' poses.csv): one per keyframe of the adjustment — those that see a
    // spacer track, so only keyframes with a detection (measured: 108 of the 182 with one; the rest hold only
    // detections the association leaves out) — under its store key, in capture order, nearer the truth than
    // the reported ones.
    let poses = &last.outcome.poses;
    let detected: std::collections::BTreeSet<u32> = scene
        .input
        .keyframes
        .iter()
        .filter(|k| !k.detections.is_empty())
        .map(|k| k.seq)
        .collect();
    assert!(
        poses.iter().all(|p| detected.contains(&p.frame_id)),
        "a pose of a keyframe without a detection"
    );
    assert!(
        poses.len() * 2 >= detected.len(),
        "{} poses of {} keyframes with a detection",
        poses.len(),
        detected.len()
    );
    assert!(
        poses
            .windows(2)
            .all(|w| w[0].capture_time_us < w[1].capture_time_us)
    );
    let (mut reported_sq, mut adjusted_sq, mut centre_sq) = (0.0, 0.0, 0.0);
    for p in poses {
        let seq = p.frame_id as usize;
        let kf = &scene.input.keyframes[seq];
        assert_eq!(
            (kf.seq, kf.capture_time_us),
            (p.frame_id, p.capture_time_us)
        );
        let truth = &scene.true_attitudes[seq];
        reported_sq += kf.world_from_camera.angle_to(truth).powi(2);
        adjusted_sq += p.world_from_camera.angle_to(truth).powi(2);
        centre_sq += (p.centre_enu_m - scene.true_centres[seq]).norm_squared();
    }
    let rms = |s: f64| (s / poses.len() as f64).sqrt();
    println!(
        "adjusted poses: {} of {n_kf}; attitude error RMS {:.4}° reported, {:.4}° adjusted; centre error RMS {:.3} m",
        poses.len(),
        rms(reported_sq).to_degrees(),
        rms(adjusted_sq).to_degrees(),
        rms(centre_sq)
    );
    // Measured 0.049° against 0.707° reported (the scene's boresight is in the reported poses).
    assert!(rms(adjusted_sq) < 0.1f64.to_radians() && rms(reported_sq) > 0.5f64.to_radians());
    assert!(rms(centre_sq) < 0.05);

    // Latency: last observation of a span → first published solution that contains that keyframe and
    // reads the span out (both phases ok).
    for (&span, &i_last) in &last_obs {
        let t_obs = sent_at[i_last];
        let (t_read, sol) = published
            .iter()
            .find(|(_, sol)| {
                sol.n_keyframes as usize > i_last
                    && sol
                        .outcome
                        .spans
                        .iter()
                        .filter(|s| s.span == span && s.status == "ok")
                        .count()
                        == 2
            })
            .expect("span read out");
        let latency = t_read.duration_since(t_obs);
        println!(
            "span {span}: last observation keyframe {i_last} of {n_kf}, readout after {:.3} s (solution over {} keyframes)",
            latency.as_secs_f64(),
            sol.n_keyframes
        );
        // Debounce (one solve interval) + a solve of the whole survey so far, with slack for a
        // loaded debug build.
        assert!(
            latency < SOLVE_INTERVAL + Duration::from_secs(5),
            "{latency:?}"
        );
    }

    // Offline: the recorded capture re-solved gives the same spans.
    let mut solver = pipeline(&scene);
    let replayed = sagscope_companion::replay::replay(
        &capture,
        &dir.path().join("replay.db"),
        carrier,
        &mut solver,
        0,
    )
    .unwrap();
    assert_eq!(replayed.solutions.len(), 1);
    let r = &replayed.solutions[0];
    assert_eq!(r.n_keyframes as usize, n_kf);
    assert_eq!(r.outcome.spans.len(), spans.len());
    for (a, b) in r.outcome.spans.iter().zip(spans) {
        assert_eq!((a.span, &a.phase, &a.status), (b.span, &b.phase, &b.status));
        assert_eq!(a.sag_m, b.sag_m, "replay of span {} {}", a.span, a.phase);
    }
}
