//! A short run of the memory-soak loop (`soak::run_soak`, the `soak` example's 30-minute loop)
//! with the real fp32 model on small frames: through two ground outages and a stream of faulty
//! frames and NaN telemetry the queues and the spool stay bounded, nothing stops the pipeline,
//! and after the last reconnect every keyframe has reached the ground exactly once. Counts,
//! not resident memory (that is the example's job, over 30 minutes).

use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::TractDetector;
use sagscope_firmware::soak::{SoakConfig, run_soak};
use std::path::Path;
use std::time::Duration;

#[test]
fn short_soak_keeps_queues_and_spool_bounded() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/spacer-seg-fp32.onnx");
    let mut base = OnboardConfig::default();
    // Small telemetry rings, so they wrap within the run.
    base.telemetry.buffer_capacity = 128;
    let detector = TractDetector::load(&model, base.segmenter_config()).unwrap();
    let soak = SoakConfig {
        duration: Duration::from_secs(9),
        frame_interval: Duration::from_millis(200),
        frame_width_px: 320,
        frame_height_px: 192,
        sample_interval: Duration::from_secs(1),
        outage_every: Duration::from_secs(3),
        outage_length: Duration::from_millis(1500),
        fault_every_frames: 10,
        seed: 3,
    };
    let spool = tempfile::tempdir().unwrap();
    let report = run_soak(&soak, &base, Box::new(detector), spool.path(), |_| {}).unwrap();
    let c = &report.run.counters;
    println!(
        "offered {} frames: bad {}, wrong size {}, keyframes {} ({} posed), delivered {}, \
         duplicates {}, outages {}, max spool depth {}, max in flight {}, uplink queue max {}, \
         status {}, telemetry invalid {}, buffer evicted {}",
        report.frames_offered,
        c.frames_bad,
        c.frames_wrong_size,
        c.keyframes,
        c.keyframes_posed,
        report.delivered,
        report.duplicates,
        report.outages,
        report.max_spool_depth,
        report.max_in_flight,
        report.uplink_queue_max,
        report.status_packets,
        report.run.telemetry.invalid_fields,
        report.run.telemetry_buffer.evicted,
    );
    // Every frame reached the pipeline; the faulty ones are counted and skipped.
    assert_eq!(c.frames, report.frames_offered);
    assert!(c.frames_bad >= 2 && c.frames_wrong_size >= 2, "{c:?}");
    assert!(
        report.run.telemetry.invalid_fields >= 2,
        "NaN attitudes counted"
    );
    // Keyframes go on through the outages and all arrive, once, after the last reconnect.
    assert_eq!(report.outages, 2);
    assert!(c.keyframes >= 20, "{c:?}");
    assert!(c.keyframes_posed + 2 >= c.keyframes, "{c:?}");
    assert_eq!(report.delivered, c.keyframes);
    assert_eq!(report.duplicates, 0);
    assert_eq!(report.run.unacked, 0);
    // The outages did fill the spool (samples are 1 s apart, outages 1.5 s: at least one
    // sample falls in each), and it never held more than what was produced.
    assert!(report.max_spool_depth >= 2, "{:?}", report.samples);
    assert!(report.max_spool_depth <= c.keyframes + 4);
    let window = u64::from(sagscope_protocol::reliability::RECEIVE_WINDOW);
    assert!(report.max_in_flight <= window);
    // The main loop → uplink queue is a 64-slot bounded channel.
    assert!(report.uplink_queue_max <= 64);
    // The telemetry rings wrapped and never held more than their capacity.
    let cap = base.telemetry.buffer_capacity as u64;
    assert!(report.run.telemetry_buffer.evicted > 0);
    assert!(report.samples.iter().all(|s| s.telemetry_held <= 4 * cap));
    assert!(report.samples.iter().any(|s| s.telemetry_held >= 3 * cap));
}
