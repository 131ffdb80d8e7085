//! Spacer centroids on synthetic masks with known sub-pixel centres: anti-aliased discs
//! (coverage → spacer_prob), seams, touching instances, the conductor filter, the border and the frame's edge.

use nalgebra::Vector2;
use sagscope_firmware::segment::{CLASS_CONDUCTOR, CLASS_SPACER, SegmentationOutput};
use sagscope_firmware::spacers::{CentroidWeighting, ExtractConfig, SpacerExtractor};

const STRIDE: u32 = 2;

fn empty(w: u32, h: u32) -> SegmentationOutput {
    SegmentationOutput::empty(w, h, STRIDE)
}

/// Paint a disc (centre and radius in input pixels) with 4×4 supersampled coverage per cell.
fn disc(seg: &mut SegmentationOutput, cx: f64, cy: f64, r: f64, prob_scale: f64) {
    let s = f64::from(STRIDE);
    for i in 0..seg.out_height {
        for j in 0..seg.out_width {
            let mut inside = 0;
            for a in 0..4 {
                for b in 0..4 {
                    let x = f64::from(j) * s - 0.5 + (f64::from(a) + 0.5) * s / 4.0;
                    let y = f64::from(i) * s - 0.5 + (f64::from(b) + 0.5) * s / 4.0;
                    if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                        inside += 1;
                    }
                }
            }
            let cov = f64::from(inside) / 16.0;
            let k = (i * seg.out_width + j) as usize;
            if cov >= 0.5 {
                seg.classes[k] = CLASS_SPACER;
            }
            let p = (cov * prob_scale * 255.0).round() as u8;
            seg.spacer_prob[k] = seg.spacer_prob[k].max(p);
        }
    }
}

fn conductor_row(seg: &mut SegmentationOutput, row: u32) {
    for j in 0..seg.out_width {
        let k = (row * seg.out_width + j) as usize;
        if seg.classes[k] == 0 {
            seg.classes[k] = CLASS_CONDUCTOR;
        }
    }
}

fn config(weighting: CentroidWeighting) -> ExtractConfig {
    ExtractConfig {
        weighting,
        filter_radius_px: 30.0,
        min_conductor_px: 16,
        ..ExtractConfig::default()
    }
}

#[test]
fn sub_pixel_centres_of_discs() {
    let mut worst = [0.0f64; 2];
    for (k, weighting) in [CentroidWeighting::Probability, CentroidWeighting::Area]
        .into_iter()
        .enumerate()
    {
        for n in 0..12 {
            let cx = 100.0 + 0.37 * f64::from(n);
            let cy = 80.0 + 0.23 * f64::from(n);
            let mut seg = empty(120, 90);
            disc(&mut seg, cx, cy, 9.0, 0.95);
            conductor_row(&mut seg, (cy / 2.0) as u32 + 6);
            let mut ex = SpacerExtractor::new(config(weighting));
            let (dets, stats) = ex.extract(&seg).unwrap();
            assert_eq!(dets.len(), 1, "{stats:?}");
            let err = (dets[0].centroid_px - Vector2::new(cx, cy)).norm();
            worst[k] = worst[k].max(err);
            let true_area = std::f64::consts::PI * 81.0;
            assert!((f64::from(dets[0].mask_area_px) - true_area).abs() < 0.15 * true_area);
            assert!(dets[0].has_conductor_support && !dets[0].in_border);
        }
    }
    // On the 2-px output grid both stay well below one input pixel (measured: soft 0.12 px).
    assert!(worst[0] < 0.15, "probability-weighted error {}", worst[0]);
    assert!(worst[1] < 0.35, "area-weighted error {}", worst[1]);
}

#[test]
fn seam_does_not_split_a_spacer() {
    // Two tiles disagreed slightly in probability along column 60 (a seam): still one instance.
    let mut seg = empty(120, 90);
    disc(&mut seg, 121.0, 90.0, 10.0, 0.9);
    for i in 0..90u32 {
        for j in 60..120u32 {
            let k = (i * 120 + j) as usize;
            seg.spacer_prob[k] = (f64::from(seg.spacer_prob[k]) * 0.8).round() as u8;
        }
    }
    conductor_row(&mut seg, 40);
    let mut ex = SpacerExtractor::new(config(CentroidWeighting::Area));
    let (dets, _) = ex.extract(&seg).unwrap();
    assert_eq!(dets.len(), 1);
    assert!((dets[0].centroid_px - Vector2::new(121.0, 90.0)).norm() < 0.35);
}

/// Paint an ellipse (centre, semi-axes and rotation in input pixels / radians) with 4×4
/// supersampled coverage per cell.
fn ellipse(seg: &mut SegmentationOutput, c: Vector2<f64>, a: f64, b: f64, angle: f64) {
    let s = f64::from(STRIDE);
    let (sin, cos) = angle.sin_cos();
    for i in 0..seg.out_height {
        for j in 0..seg.out_width {
            let mut inside = 0;
            for u in 0..4 {
                for v in 0..4 {
                    let x = f64::from(j) * s - 0.5 + (f64::from(u) + 0.5) * s / 4.0 - c.x;
                    let y = f64::from(i) * s - 0.5 + (f64::from(v) + 0.5) * s / 4.0 - c.y;
                    let (p, q) = (cos * x + sin * y, -sin * x + cos * y);
                    if (p / a).powi(2) + (q / b).powi(2) <= 1.0 {
                        inside += 1;
                    }
                }
            }
            let cov = f64::from(inside) / 16.0;
            let k = (i * seg.out_width + j) as usize;
            if cov >= 0.5 {
                seg.classes[k] = CLASS_SPACER;
            }
            let p = (cov * 0.95 * 255.0).round() as u8;
            seg.spacer_prob[k] = seg.spacer_prob[k].max(p);
        }
    }
}

#[test]
fn touching_instances_are_split_with_accurate_centres() {
    // Pairs of touching discs (r = 10 px, centres 19 px apart: the masks overlap by 1 px) at
    // sub-pixel offsets and several directions.
    let mut worst_px = 0.0f64;
    let mut cases = 0;
    for n in 0..6 {
        for angle_deg in [0.0f64, 30.0, 90.0, 135.0] {
            let t = angle_deg.to_radians();
            let mid = Vector2::new(140.0 + 0.31 * f64::from(n), 90.0 + 0.17 * f64::from(n));
            let half = Vector2::new(t.cos(), t.sin()) * 9.5;
            let (a, b) = (mid - half, mid + half);
            let mut seg = empty(140, 90);
            disc(&mut seg, a.x, a.y, 10.0, 0.95);
            disc(&mut seg, b.x, b.y, 10.0, 0.95);
            conductor_row(&mut seg, 60);
            let mut ex = SpacerExtractor::new(ExtractConfig {
                filter_radius_px: 60.0,
                ..config(CentroidWeighting::Probability)
            });
            let (dets, stats) = ex.extract(&seg).unwrap();
            assert_eq!(stats.components, 1, "the discs touch");
            assert_eq!(dets.len(), 2, "n {n} angle {angle_deg}: {stats:?}");
            assert!(dets.iter().all(|d| d.split));
            for truth in [a, b] {
                let err = dets
                    .iter()
                    .map(|d| (d.centroid_px - truth).norm())
                    .fold(f64::INFINITY, f64::min);
                worst_px = worst_px.max(err);
            }
            cases += 1;
        }
    }
    println!("touching discs: {cases} pairs, worst centre error {worst_px:.3} px");
    // The cells on the dividing line are shared by where the estimated radical line crosses
    // them; measured worst 0.29 px over the 48 centres (most below 0.2 px; without the sharing
    // the hard watershed line on the 2-px grid gave 0.52 px).
    assert!(worst_px < 0.35, "worst centre error {worst_px} px");

    // Without the split the merged centre lies between them: a bad feature point.
    let mut seg = empty(140, 90);
    let (a, b) = (Vector2::new(100.0, 90.0), Vector2::new(119.0, 90.0));
    disc(&mut seg, a.x, a.y, 10.0, 0.95);
    disc(&mut seg, b.x, b.y, 10.0, 0.95);
    conductor_row(&mut seg, 52);
    let mut ex = SpacerExtractor::new(ExtractConfig {
        split: sagscope_firmware::spacers::SplitConfig {
            enabled: false,
            ..Default::default()
        },
        ..config(CentroidWeighting::Area)
    });
    let (merged, _) = ex.extract(&seg).unwrap();
    assert_eq!(merged.len(), 1);
    assert!((merged[0].centroid_px.x - (a.x + b.x) / 2.0).abs() < 1.0);
}

#[test]
fn elongated_and_bumpy_spacers_are_not_split() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut worst_px = 0.0f64;
    for n in 0..24 {
        let c = Vector2::new(140.0 + rng.random::<f64>(), 90.0 + rng.random::<f64>());
        let angle = rng.random::<f64>() * std::f64::consts::PI;
        // Bars 30–50 px long, 6–10 px thick: a spacer seen from above.
        let a = 15.0 + 10.0 * rng.random::<f64>();
        let b = 3.0 + 2.0 * rng.random::<f64>();
        let mut seg = empty(140, 90);
        ellipse(&mut seg, c, a, b, angle);
        // A bumpy probability and a ragged outline: flip some edge cells (coverage between
        // 1/4 and 3/4) on or off.
        for k in 0..seg.classes.len() {
            let p0 = seg.spacer_prob[k];
            let noise: f64 = rng.random();
            if (60..182).contains(&p0) && noise < 0.15 {
                seg.classes[k] = if seg.classes[k] == CLASS_SPACER {
                    0
                } else {
                    CLASS_SPACER
                };
            }
            if p0 > 0 {
                let bump = 0.6 + 0.4 * rng.random::<f64>();
                seg.spacer_prob[k] = (f64::from(p0) * bump) as u8;
            }
        }
        conductor_row(&mut seg, 60);
        let mut ex = SpacerExtractor::new(ExtractConfig {
            filter_radius_px: 80.0,
            keep_unsupported: true,
            ..config(CentroidWeighting::Probability)
        });
        let (dets, stats) = ex.extract(&seg).unwrap();
        let big: Vec<_> = dets.iter().filter(|d| d.mask_area_px > 40).collect();
        assert_eq!(big.len(), 1, "bar {n} ({a:.1}×{b:.1} px) split: {stats:?}");
        assert!(!big[0].split);
        worst_px = worst_px.max((big[0].centroid_px - c).norm());
    }
    // The flipped edge cells move the centre (a random ragged outline, not a bias).
    println!("bumpy bars: worst centre error {worst_px:.3} px");
    assert!(worst_px < 1.0, "worst centre error {worst_px} px");
}

#[test]
fn touching_spacer_across_a_seam_is_split_but_one_spacer_on_a_seam_is_not() {
    // A seam (a probability step between two tiles) through the middle of one disc keeps it
    // whole; two touching discs with the seam between them still split.
    let mut seg = empty(140, 90);
    disc(&mut seg, 129.0, 90.0, 10.0, 0.95);
    disc(&mut seg, 148.0, 90.0, 10.0, 0.95);
    for i in 0..90u32 {
        for j in 65..140u32 {
            let k = (i * 140 + j) as usize;
            seg.spacer_prob[k] = (f64::from(seg.spacer_prob[k]) * 0.8).round() as u8;
        }
    }
    conductor_row(&mut seg, 52);
    let mut ex = SpacerExtractor::new(config(CentroidWeighting::Area));
    let (dets, stats) = ex.extract(&seg).unwrap();
    assert_eq!(dets.len(), 2, "{stats:?}");
    let mut xs: Vec<f64> = dets.iter().map(|d| d.centroid_px.x).collect();
    xs.sort_by(f64::total_cmp);
    assert!(
        (xs[0] - 129.0).abs() < 0.4 && (xs[1] - 148.0).abs() < 0.4,
        "{xs:?}"
    );
}

#[test]
fn false_detection_filter_and_border_flag() {
    let mut seg = empty(200, 120);
    disc(&mut seg, 200.0, 120.0, 8.0, 0.9); // on a conductor
    disc(&mut seg, 300.0, 60.0, 8.0, 0.9); // far from any conductor: a false detection
    disc(&mut seg, 20.0, 122.0, 8.0, 0.9); // on the conductor, inside the 10 % border
    conductor_row(&mut seg, 64);
    let mut ex = SpacerExtractor::new(config(CentroidWeighting::Probability));
    let (dets, stats) = ex.extract(&seg).unwrap();
    assert_eq!(stats.unsupported, 1);
    assert_eq!(dets.len(), 2);
    assert_eq!(dets.iter().filter(|d| d.in_border).count(), 1);
    // Keeping unsupported ones flags them instead.
    let mut ex = SpacerExtractor::new(ExtractConfig {
        keep_unsupported: true,
        ..config(CentroidWeighting::Probability)
    });
    let (dets, _) = ex.extract(&seg).unwrap();
    assert_eq!(dets.len(), 3);
    assert_eq!(dets.iter().filter(|d| !d.has_conductor_support).count(), 1);
}

#[test]
fn a_spacer_the_frame_cuts_is_flagged_and_a_whole_one_is_not() {
    // Grid 200 × 120 cells, stride 2: the frame is 400 × 240 px. Each disc sits on a conductor.
    let cases = [
        // (centre x, centre y, radius): cut by the left edge, by the bottom edge, whole one cell inside
        // the left edge, whole in the middle.
        ((3.0, 128.5), 8.0, true),
        ((200.0, 236.0), 8.0, true),
        ((10.5, 128.5), 8.0, false),
        ((200.0, 128.5), 8.0, false),
    ];
    for ((cx, cy), r, cut) in cases {
        let mut seg = empty(200, 120);
        disc(&mut seg, cx, cy, r, 0.95);
        conductor_row(&mut seg, (cy / 2.0) as u32);
        let mut ex = SpacerExtractor::new(ExtractConfig {
            keep_unsupported: true,
            ..config(CentroidWeighting::Probability)
        });
        let (dets, stats) = ex.extract(&seg).unwrap();
        assert_eq!(dets.len(), 1, "{stats:?}");
        let d = &dets[0];
        assert_eq!(d.frame_cut, cut, "disc at ({cx}, {cy}): {d:?}");
        assert_eq!(stats.frame_cut, u32::from(cut));
        let err = (d.mask_centroid_px - Vector2::new(cx, cy)).norm();
        if cut {
            // What the flag is for: the visible part's centroid lies well inward of the centre.
            assert!(
                err > 1.5,
                "disc at ({cx}, {cy}): centroid only {err:.2} px off"
            );
        } else {
            assert!(err < 0.5, "disc at ({cx}, {cy}): centroid {err:.2} px off");
        }
    }
}

#[test]
fn inconsistent_grid_is_an_error_not_a_panic() {
    let mut seg = empty(10, 10);
    seg.classes.truncate(50);
    let mut ex = SpacerExtractor::new(ExtractConfig::default());
    assert!(ex.extract(&seg).is_err());
}

#[test]
fn a_near_spacer_whose_conductors_lie_beyond_the_radius_keeps_its_support() {
    // A spacer bar 160 px long (a near quad-bundle spacer) holding conductors at its two ends:
    // its centroid is 80 px from either conductor, beyond the 30 px radius, but the disc grows
    // by half the mask's extent. The same bar with no conductor near its ends is dropped.
    let bar = |seg: &mut SegmentationOutput| {
        ellipse(seg, Vector2::new(200.0, 120.0), 6.0, 80.0, 0.0);
    };
    let mut seg = empty(200, 120);
    bar(&mut seg);
    conductor_row(&mut seg, 20); // y = 41 px, the bar's top end
    conductor_row(&mut seg, 99); // y = 199 px, its bottom end
    let mut ex = SpacerExtractor::new(config(CentroidWeighting::Probability));
    let (dets, stats) = ex.extract(&seg).unwrap();
    assert_eq!((dets.len(), stats.unsupported), (1, 0), "{stats:?}");
    assert!(dets[0].has_conductor_support);
    assert!((dets[0].centroid_px - Vector2::new(200.0, 120.0)).norm() < 1.0);

    let mut lone = empty(200, 160);
    bar(&mut lone);
    conductor_row(&mut lone, 130); // y = 261 px: 61 px beyond the bar's end
    let (dets, stats) = ex.extract(&lone).unwrap();
    assert_eq!((dets.len(), stats.unsupported), (0, 1), "{stats:?}");
}

/// The frame's point symmetry moves a mask centroid that is off (a mask missing one end of its spacer)
/// to the spacer's centre, and a frame that is not the segmented one is an error.
#[test]
fn the_frame_symmetry_corrects_a_lopsided_mask() {
    use sagscope_firmware::frame::RgbFrame;
    use sagscope_firmware::segment::synth::spacer_scene;
    use sagscope_firmware::spacers::ExtractError;
    let (cx, cy) = (121.3, 90.6);
    // The image: a dark bar (the spacer) with two conductors through its ends, on a brighter
    // ground with a gradient, anti-aliased.
    let (w, h) = (240u32, 180u32);
    let frame = spacer_scene(w, h, (cx, cy), 0.0, (2.0, 10.0), 8.0, 1e9);
    // The mask: only the upper 2/3 of the bar (its lower end missed), 4 px off in y.
    let mut seg = empty(w / STRIDE, h / STRIDE);
    ellipse(&mut seg, Vector2::new(cx, cy - 4.0), 2.5, 7.0, 0.0);
    conductor_row(&mut seg, ((cy - 8.0) / 2.0) as u32);
    conductor_row(&mut seg, ((cy + 8.0) / 2.0) as u32);
    let mut ex = SpacerExtractor::new(ExtractConfig::default());
    let (plain, _) = ex.extract(&seg).unwrap();
    let (refined, stats) = ex.extract_with_image(&seg, &frame).unwrap();
    assert_eq!((plain.len(), refined.len(), stats.refined), (1, 1, 1));
    let truth = Vector2::new(cx, cy);
    let (p, r) = (&plain[0], &refined[0]);
    assert!(!p.refined && r.refined);
    assert_eq!(p.mask_centroid_px, r.mask_centroid_px);
    assert!((p.centroid_px - truth).norm() > 3.0, "{:?}", p.centroid_px);
    assert!((r.centroid_px - truth).norm() < 0.2, "{:?}", r.centroid_px);

    let other = RgbFrame::filled(w, h + 2, [0, 0, 0]);
    assert!(matches!(
        ex.extract_with_image(&seg, &other),
        Err(ExtractError::FrameMismatch { .. })
    ));
}

/// A spacer whose conductors the net marked in a few cells only (8 px: under `min_conductor_px` 32,
/// over `min_conductor_px_confirmed` 4) passes the filter where the image's point symmetry confirms
/// it, and only there: not without the frame, not on a frame with no centre (flat), and not with
/// support under the confirmed floor.
#[test]
fn the_symmetry_confirms_a_spacer_with_little_conductor_support() {
    use sagscope_firmware::frame::RgbFrame;
    use sagscope_firmware::segment::synth::spacer_scene;
    let (cx, cy) = (121.3, 90.6);
    let (w, h) = (240u32, 180u32);
    let frame = spacer_scene(w, h, (cx, cy), 0.0, (2.0, 10.0), 8.0, 1e9);
    let seg_with = |conductor_cells: u32| {
        let mut seg = empty(w / STRIDE, h / STRIDE);
        ellipse(&mut seg, Vector2::new(cx + 0.8, cy - 1.5), 2.5, 9.0, 0.0);
        let row = ((cy - 8.0) / 2.0) as u32;
        for j in 0..conductor_cells {
            let k = (row * seg.out_width + 40 + j) as usize;
            seg.classes[k] = CLASS_CONDUCTOR;
        }
        seg
    };
    let config = ExtractConfig::default();
    assert_eq!(
        (config.min_conductor_px, config.min_conductor_px_confirmed),
        (32, 4)
    );
    let mut ex = SpacerExtractor::new(config);
    let weak = seg_with(2);
    let (dets, stats) = ex.extract_with_image(&weak, &frame).unwrap();
    assert_eq!((dets.len(), stats.unsupported), (1, 0), "{stats:?}");
    let d = &dets[0];
    assert!(d.refined && d.has_conductor_support && d.conductor_support_px == 8);
    assert!((d.centroid_px - Vector2::new(cx, cy)).norm() < 0.2, "{d:?}");
    // Without the frame, or on a frame with no centre of symmetry, 8 px is too little.
    let (dets, stats) = ex.extract(&weak).unwrap();
    assert_eq!((dets.len(), stats.unsupported), (0, 1), "{stats:?}");
    let flat = RgbFrame::filled(w, h, [100, 100, 100]);
    let (dets, stats) = ex.extract_with_image(&weak, &flat).unwrap();
    assert_eq!((dets.len(), stats.unsupported), (0, 1), "{stats:?}");
    // No conductor cell at all is under the confirmed floor; 32 px passes without the symmetry.
    let (dets, _) = ex.extract_with_image(&seg_with(0), &frame).unwrap();
    assert!(dets.is_empty());
    let (dets, _) = ex.extract(&seg_with(8)).unwrap();
    assert_eq!(dets.len(), 1);
    assert!(dets[0].has_conductor_support && !dets[0].refined);
}
