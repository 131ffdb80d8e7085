//! Training data export: tiles cut from rendered frames with domain randomisation, written as PNG images, mask
//! PNGs (class ids 0 background, 1 conductor, 2 spacer) and a COCO instance JSON (spacers as compressed RLE,
//! readable by pycocotools).
//!
//! Each tile is rendered directly as a window of a full 3840×2160 frame (the renderer draws any window), so
//! partial spacers at tile edges, distortion and scale are exactly those of real frames. Randomised per world:
//! span, sag, bundle type (2/4/6), spacing, conductor diameter, phases, ground wires, terrain and land cover;
//! per tile: camera distance (8–60 m), viewing direction and roll, lighting, white balance, blur, noise, JPEG
//! quality and spacer looks. Tiles are biased towards spacers (≈65 %) and conductors (≈25 %).
//!
//! The test split draws its seeds from a different stream and, by default, uses land covers never used in
//! training (gravel, snow, wetland).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sagscope_protocol::camera::CameraModel;
use serde::Serialize;

use crate::render::background::{Cover, hash};
use crate::render::effects::Effects;
use crate::render::parts::SpacerStyle;
use crate::render::textures::{PhotoTextures, TextureError};
use crate::render::{CameraPose, RenderOptions, Scene, Viewport};
use crate::scenario::{
    CameraSpec, ConductorSpec, FlightSpec, GroundWireSpec, LineSpec, OriginSpec, PhaseSpec,
    Scenario, SensorSpec, SpanSpec, TerrainSpec, TowerSpec, WindSpec,
};
use crate::world::World;

/// Which split a dataset is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    /// Training data.
    Train,
    /// Held-out test data (other seeds, other land covers).
    Test,
}

impl Split {
    fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }

    /// Land covers of the split when none are given.
    pub fn default_covers(self) -> Vec<Cover> {
        let names: &[&str] = match self {
            Split::Train => &[
                "grass", "crops", "forest", "road", "water", "houses", "soil",
            ],
            Split::Test => &["gravel", "snow", "wetland"],
        };
        names.iter().filter_map(|n| Cover::from_name(n)).collect()
    }
}

/// Why the export failed.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// File system error.
    #[error("writing {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// PNG encoding failed.
    #[error("encoding {path}: {source}")]
    Image {
        /// The path.
        path: PathBuf,
        /// The error.
        source: image::ImageError,
    },
    /// Bad parameters.
    #[error("bad dataset parameters: {0}")]
    Params(String),
    /// The photo textures cannot be used.
    #[error(transparent)]
    Textures(#[from] TextureError),
}

/// Export parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// Output directory.
    pub out: PathBuf,
    /// Number of tiles.
    pub count: usize,
    /// Tile side, pixels.
    pub tile: u32,
    /// Seed.
    pub seed: u64,
    /// Split.
    pub split: Split,
    /// Land covers (empty = the split's default).
    pub covers: Vec<Cover>,
    /// Tiles per randomised world.
    pub tiles_per_world: usize,
    /// Directory of photo textures used as extra land cover (see [`crate::render::textures`]); `None` = the
    /// procedural covers only (the default, and the output is then unchanged).
    pub textures: Option<PathBuf>,
}

/// A COCO image record.
#[derive(Debug, Clone, Serialize)]
struct CocoImage {
    id: u64,
    file_name: String,
    width: u32,
    height: u32,
    mask_file: String,
}

/// A COCO RLE.
#[derive(Debug, Clone, Serialize)]
struct CocoRle {
    size: [u32; 2],
    counts: String,
}

/// A COCO annotation (plus sagscope extras).
#[derive(Debug, Clone, Serialize)]
struct CocoAnnotation {
    id: u64,
    image_id: u64,
    category_id: u32,
    segmentation: CocoRle,
    area: u64,
    bbox: [f64; 4],
    iscrowd: u8,
    /// Projected geometric centre in tile pixels.
    centre_px: [f64; 2],
    /// Visible fraction of the spacer (tile edges, occlusion).
    visibility: f64,
    /// Depth of the centre, metres.
    depth_m: f64,
}

#[derive(Debug, Serialize)]
struct CocoCategory {
    id: u32,
    name: &'static str,
    supercategory: &'static str,
}

#[derive(Debug, Serialize)]
struct Coco {
    info: serde_json::Value,
    images: Vec<CocoImage>,
    annotations: Vec<CocoAnnotation>,
    categories: Vec<CocoCategory>,
}

/// COCO compressed RLE of a binary mask (row-major `w × h` input; COCO runs are column-major).
pub fn coco_rle(mask: &[bool], w: usize, h: usize) -> String {
    let mut counts: Vec<i64> = Vec::new();
    let mut current = false;
    let mut run = 0i64;
    for x in 0..w {
        for y in 0..h {
            let v = mask[y * w + x];
            if v != current {
                counts.push(run);
                run = 0;
                current = v;
            }
            run += 1;
        }
    }
    counts.push(run);
    let mut s = String::new();
    for i in 0..counts.len() {
        let mut x = counts[i];
        if i > 2 {
            x -= counts[i - 2];
        }
        let mut more = true;
        while more {
            let mut c = x & 0x1f;
            x >>= 5;
            more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                c |= 0x20;
            }
            s.push((c as u8 + 48) as char);
        }
    }
    s
}

/// Decodes a COCO compressed RLE back into run lengths (for tests).
pub fn coco_rle_decode(s: &str) -> Vec<i64> {
    let b = s.as_bytes();
    let mut counts = Vec::new();
    let mut p = 0;
    while p < b.len() {
        let (mut x, mut k, mut more) = (0i64, 0, true);
        while more {
            let c = i64::from(b[p]) - 48;
            x |= (c & 0x1f) << (5 * k);
            more = c & 0x20 != 0;
            p += 1;
            k += 1;
            if !more && (c & 0x10) != 0 {
                x |= -1i64 << (5 * k);
            }
        }
        if counts.len() > 2 {
            x += counts[counts.len() - 2];
        }
        counts.push(x);
    }
    counts
}

/// Share of the land-cover cells drawn with photo textures when a texture directory is given (per world,
/// uniform in this range).
const PHOTO_SHARE_MIN: f64 = 0.25;
const PHOTO_SHARE_MAX: f64 = 0.6;

/// A randomised one- or two-span world for training.
fn random_scenario(rng: &mut ChaCha8Rng, seed: u64, covers: &[Cover]) -> Scenario {
    let n_spans = rng.random_range(1..=2usize);
    let mut towers = Vec::new();
    let mut spans = Vec::new();
    let mut ground = 80.0;
    for i in 0..=n_spans {
        let span_m: f64 = rng.random_range(150.0..450.0);
        if i > 0 {
            ground += rng.random_range(-0.1..0.1) * span_m;
        }
        towers.push(TowerSpec {
            id: format!("R{i}"),
            span_m: if i > 0 { span_m } else { 0.0 },
            turn_deg: if i > 0 {
                rng.random_range(-8.0..8.0)
            } else {
                0.0
            },
            ground_h_m: Some(ground),
            attach_h_m: rng.random_range(20.0..45.0),
        });
        if i > 0 {
            spans.push(SpanSpec {
                sag_m: Some(span_m * rng.random_range(0.015..0.05)),
                horizontal_tension_n: None,
                spacers: (span_m / rng.random_range(40.0..65.0)).round() as u32,
            });
        }
    }
    let sub = *[2u32, 4, 4, 6].choose(rng).unwrap_or(&4);
    let spacing = rng.random_range(0.35..0.5);
    let n_phases = *[1usize, 1, 2, 3].choose(rng).unwrap_or(&1);
    let sep = rng.random_range(6.0..10.0);
    let phases = (0..n_phases)
        .map(|k| PhaseSpec {
            name: ["A", "B", "C"][k].into(),
            lateral_m: (k as f64 - (n_phases - 1) as f64 / 2.0) * sep,
            height_offset_m: 0.0,
            subconductors: sub,
            bundle_spacing_m: spacing,
        })
        .collect();
    let ground_wires = if rng.random_bool(0.4) {
        vec![GroundWireSpec {
            lateral_m: rng.random_range(-5.0..5.0),
            height_above_attach_m: rng.random_range(2.0..5.0),
            diameter_m: 0.013,
            sag_ratio: 0.8,
        }]
    } else {
        Vec::new()
    };
    let mut cover_names: Vec<String> = covers.iter().map(|c| c.name().to_string()).collect();
    cover_names.retain(|_| rng.random_bool(0.7));
    if cover_names.is_empty() {
        cover_names.push(
            covers
                .choose(rng)
                .map(|c| c.name())
                .unwrap_or("grass")
                .into(),
        );
    }
    Scenario {
        name: "random".into(),
        seed,
        origin: OriginSpec {
            lat_deg: 30.0,
            lon_deg: 114.0,
            h_m: 80.0,
        },
        terrain: TerrainSpec {
            base_h_m: 80.0,
            relief_m: rng.random_range(0.0..15.0),
            relief_wavelength_m: 300.0,
            grid_step_m: 20.0,
            corridor_half_width_m: 50.0,
            covers: cover_names,
        },
        line: LineSpec {
            azimuth_deg: rng.random_range(0.0..360.0),
            towers,
            spans,
            phases,
            ground_wires,
            conductor: ConductorSpec {
                diameter_m: rng.random_range(0.018..0.036),
                weight_n_per_m: 15.0,
            },
        },
        wind: WindSpec::default(),
        flight: FlightSpec {
            height_above_attach_m: 13.0,
            lateral_offset_m: 0.0,
            speed_m_s: 5.0,
            gimbal_pitch_deg: -35.0,
            gimbal_yaw_deg: 0.0,
            frame_rate_hz: 1.0,
            start_time_us: 0,
            lead_in_m: 0.0,
            turn_radius_m: 30.0,
            return_pass: false,
            return_lateral_offset_m: None,
        },
        sensors: SensorSpec::default(),
        camera: CameraSpec::default(),
        link: Default::default(),
        onboard: Default::default(),
    }
}

fn random_effects(rng: &mut ChaCha8Rng) -> Effects {
    Effects {
        exposure: rng.random_range(0.6..1.5),
        gamma: rng.random_range(0.85..1.15),
        white_balance: [
            rng.random_range(0.92..1.08),
            1.0,
            rng.random_range(0.92..1.08),
        ],
        blur_px: if rng.random_bool(0.3) {
            rng.random_range(1..=2)
        } else {
            0
        },
        noise_sigma: rng.random_range(0.5..6.0),
        jpeg_quality: if rng.random_bool(0.6) {
            rng.random_range(50..=95)
        } else {
            0
        },
        seed: rng.random(),
    }
}

fn random_style(rng: &mut ChaCha8Rng) -> SpacerStyle {
    let g = rng.random_range(0.45..0.85);
    SpacerStyle {
        clamp_r_m: 0.03 * rng.random_range(0.7..1.4),
        clamp_half_len_m: 0.07 * rng.random_range(0.7..1.5),
        arm_r_m: 0.02 * rng.random_range(0.7..1.4),
        frame_body: rng.random_bool(0.6),
        rgb: [g, g, g * rng.random_range(0.95..1.02)],
    }
}

/// Picks a camera pose looking at `target` from 8–60 m, from above, with random roll and off-centre aim.
fn random_pose(rng: &mut ChaCha8Rng, world: &World, target: Vector3<f64>) -> Option<CameraPose> {
    for _ in 0..20 {
        let dist: f64 = rng.random_range(8.0f64.ln()..60.0f64.ln()).exp();
        let elev: f64 = rng.random_range(15.0f64..89.0).to_radians();
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let dir = Vector3::new(elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
        let centre = target + dir * dist;
        if centre.z < world.terrain.height_m(centre.x, centre.y) + 3.0 {
            continue;
        }
        let base = CameraPose::look_at(centre, target)?;
        let roll = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-3.2..3.2));
        let tilt = UnitQuaternion::from_euler_angles(
            rng.random_range(-0.25..0.25),
            rng.random_range(-0.35..0.35),
            0.0,
        );
        return Some(CameraPose {
            centre_enu: centre,
            world_from_camera: base.world_from_camera * tilt * roll,
        });
    }
    None
}

/// Writes a dataset; returns the number of tiles written and the number of spacer annotations.
pub fn export(cfg: &DatasetConfig) -> Result<(usize, usize), DatasetError> {
    if cfg.tile < 16 || cfg.tile > 2048 {
        return Err(DatasetError::Params(format!(
            "tile {} not in 16..2048",
            cfg.tile
        )));
    }
    let covers = if cfg.covers.is_empty() {
        cfg.split.default_covers()
    } else {
        cfg.covers.clone()
    };
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DatasetError::Io { path, source }
    };
    let img_dir = cfg.out.join("images");
    let mask_dir = cfg.out.join("masks");
    std::fs::create_dir_all(&img_dir).map_err(io(&img_dir))?;
    std::fs::create_dir_all(&mask_dir).map_err(io(&mask_dir))?;
    let split = cfg.split.name();
    let stream = match cfg.split {
        Split::Train => 0x7a1e_0000_0000_0000u64,
        Split::Test => 0x7e57_0000_0000_0000u64,
    };
    let camera = CameraModel::phantom4rtk();
    let t = cfg.tile;
    let photos = match &cfg.textures {
        Some(dir) => Some(Arc::new(PhotoTextures::load_dir(dir)?)),
        None => None,
    };
    let mut info = serde_json::json!({
        "description": format!("sagscope-sim {split} tiles"),
        "seed": cfg.seed,
        "tile": t,
        "covers": covers.iter().map(|c| c.name()).collect::<Vec<_>>(),
        "classes": {"0": "background", "1": "conductor", "2": "spacer"},
    });
    if let (Some(p), Some(obj)) = (&photos, info.as_object_mut()) {
        obj.insert("photo_textures".into(), serde_json::json!(p.names()));
    }
    let mut coco = Coco {
        info,
        images: Vec::new(),
        annotations: Vec::new(),
        categories: vec![CocoCategory {
            id: 1,
            name: "spacer",
            supercategory: "line",
        }],
    };
    let per_world = cfg.tiles_per_world.max(1);
    let mut written = 0usize;
    let mut world_k = 0u64;
    while written < cfg.count {
        let wseed = hash(cfg.seed ^ stream ^ world_k);
        world_k += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(wseed);
        let scenario = random_scenario(&mut rng, wseed, &covers);
        let world = match World::build(&scenario) {
            Ok(w) => w,
            Err(e) if world_k > 1000 + 10 * written as u64 => {
                return Err(DatasetError::Params(format!(
                    "random worlds keep failing: {e}"
                )));
            }
            Err(_) => continue,
        };
        let cell_covers: Vec<Cover> = scenario
            .terrain
            .covers
            .iter()
            .filter_map(|n| Cover::from_name(n))
            .collect();
        let mut scene = Scene::new(world, camera, &cell_covers, wseed);
        let g = rng.random_range(0.7..1.3);
        scene.shader_mut().gain = [g, g, g];
        if let Some(p) = &photos {
            // From the world seed, not the tile stream: images change, masks and annotations do not.
            let share = PHOTO_SHARE_MIN
                + (hash(wseed ^ 0x7e47) & 0xffff) as f64 / 65535.0
                    * (PHOTO_SHARE_MAX - PHOTO_SHARE_MIN);
            scene.shader_mut().set_photos(Some(Arc::clone(p)), share);
        }
        let spacers: Vec<_> = scene.world().spacers().map(|s| s.centre_enu).collect();
        for _ in 0..per_world {
            if written >= cfg.count {
                break;
            }
            scene.spacer_style = random_style(&mut rng);
            let c = rng.random_range(0.55..0.75);
            scene.conductor_rgb = [c, c, c * 0.97];
            let kind: f64 = rng.random();
            let target = if kind < 0.65 && !spacers.is_empty() {
                spacers[rng.random_range(0..spacers.len())]
            } else {
                let w = scene.world();
                let span = &w.spans[rng.random_range(0..w.spans.len())];
                let ph = &span.phases[rng.random_range(0..span.phases.len())];
                let x = rng.random_range(0.0..ph.wire.catenary.span_m);
                let p = ph.wire.centre_at(x, 0.0);
                if kind > 0.9 {
                    p + Vector3::new(
                        rng.random_range(-30.0..30.0),
                        rng.random_range(-30.0..30.0),
                        -10.0,
                    )
                } else {
                    p
                }
            };
            let Some(pose) = random_pose(&mut rng, scene.world(), target) else {
                continue;
            };
            let Some((px, _)) = scene.project(&pose, &target) else {
                continue;
            };
            let off = Vector2::new(rng.random_range(-0.15..1.15), rng.random_range(-0.15..1.15))
                * f64::from(t);
            let x0 = (px.x - off.x)
                .round()
                .clamp(0.0, f64::from(camera.width_px - t)) as i32;
            let y0 = (px.y - off.y)
                .round()
                .clamp(0.0, f64::from(camera.height_px - t)) as i32;
            let vp = Viewport {
                x0,
                y0,
                width: t,
                height: t,
            };
            let opts = RenderOptions {
                time_s: 0.0,
                effects: random_effects(&mut rng),
                towers: true,
                dampers: true,
            };
            let view = scene.render(&pose, &opts, &vp);
            let id = written as u64 + 1;
            let name = format!("{split}_{id:06}.png");
            let img_path = img_dir.join(&name);
            image::save_buffer(&img_path, &view.canvas.rgb, t, t, image::ColorType::Rgb8).map_err(
                |source| DatasetError::Image {
                    path: img_path.clone(),
                    source,
                },
            )?;
            let mask_path = mask_dir.join(&name);
            image::save_buffer(&mask_path, &view.canvas.class, t, t, image::ColorType::L8)
                .map_err(|source| DatasetError::Image {
                    path: mask_path.clone(),
                    source,
                })?;
            coco.images.push(CocoImage {
                id,
                file_name: format!("images/{name}"),
                width: t,
                height: t,
                mask_file: format!("masks/{name}"),
            });
            let (w, h) = (t as usize, t as usize);
            for s in &view.spacers {
                let mask: Vec<bool> = view
                    .canvas
                    .instance
                    .iter()
                    .map(|i| *i == s.instance_id)
                    .collect();
                let (mut xmin, mut ymin, mut xmax, mut ymax) = (usize::MAX, usize::MAX, 0, 0);
                let mut area = 0u64;
                for y in 0..h {
                    for x in 0..w {
                        if mask[y * w + x] {
                            area += 1;
                            xmin = xmin.min(x);
                            ymin = ymin.min(y);
                            xmax = xmax.max(x);
                            ymax = ymax.max(y);
                        }
                    }
                }
                if area == 0 {
                    continue;
                }
                coco.annotations.push(CocoAnnotation {
                    id: coco.annotations.len() as u64 + 1,
                    image_id: id,
                    category_id: 1,
                    segmentation: CocoRle {
                        size: [t, t],
                        counts: coco_rle(&mask, w, h),
                    },
                    area,
                    bbox: [
                        xmin as f64,
                        ymin as f64,
                        (xmax - xmin + 1) as f64,
                        (ymax - ymin + 1) as f64,
                    ],
                    iscrowd: 0,
                    centre_px: [
                        s.centre_px[0] - f64::from(x0),
                        s.centre_px[1] - f64::from(y0),
                    ],
                    visibility: s.visibility,
                    depth_m: s.depth_m,
                });
            }
            written += 1;
        }
    }
    let json_path = cfg.out.join(format!("instances_{split}.json"));
    let mut f = std::fs::File::create(&json_path).map_err(io(&json_path))?;
    let text = serde_json::to_string(&coco).map_err(|e| DatasetError::Params(e.to_string()))?;
    f.write_all(text.as_bytes()).map_err(io(&json_path))?;
    Ok((written, coco.annotations.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rle_round_trip() {
        let (w, h) = (7, 5);
        let mask: Vec<bool> = (0..w * h).map(|i| (i * 7 + i / 3) % 5 < 2).collect();
        let counts = coco_rle_decode(&coco_rle(&mask, w, h));
        let mut back = Vec::new();
        let mut v = false;
        for c in counts {
            back.extend(std::iter::repeat_n(v, c as usize));
            v = !v;
        }
        assert_eq!(back.len(), w * h);
        for x in 0..w {
            for y in 0..h {
                assert_eq!(back[x * h + y], mask[y * w + x]);
            }
        }
        // Known value: pycocotools encodes runs [3, 2, 30] as "32n0".
        let m: Vec<bool> = (0..35).map(|i| (3..5).contains(&i)).collect();
        assert_eq!(coco_rle(&m, 1, 35), "32n0");
    }

    #[test]
    fn photo_textures_change_the_images_not_the_annotations() {
        let tex = tempfile::tempdir().unwrap();
        // A small generated texture directory: a greyscale noise patch and a colour brick-like pattern.
        let mut grey = image::GrayImage::new(64, 64);
        for (x, y, p) in grey.enumerate_pixels_mut() {
            p.0 = [(hash(u64::from(x) * 131 + u64::from(y)) % 200) as u8 + 30];
        }
        grey.save(tex.path().join("noise.png")).unwrap();
        let mut brick = image::RgbImage::new(48, 32);
        for (x, y, p) in brick.enumerate_pixels_mut() {
            let mortar = y % 8 == 0 || (x + if (y / 8) % 2 == 0 { 0 } else { 8 }) % 16 == 0;
            p.0 = if mortar {
                [200, 200, 190]
            } else {
                [150, 60, 40]
            };
        }
        brick.save(tex.path().join("brick.png")).unwrap();
        let run = |textures: Option<PathBuf>| {
            let dir = tempfile::tempdir().unwrap();
            let cfg = DatasetConfig {
                out: dir.path().to_path_buf(),
                count: 8,
                tile: 64,
                seed: 4,
                split: Split::Train,
                covers: vec![Cover::Grass, Cover::Soil],
                tiles_per_world: 4,
                textures,
            };
            export(&cfg).unwrap();
            let json: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(dir.path().join("instances_train.json")).unwrap(),
            )
            .unwrap();
            let images: Vec<Vec<u8>> = (1..=8)
                .map(|k| {
                    image::open(dir.path().join(format!("images/train_{k:06}.png")))
                        .unwrap()
                        .to_rgb8()
                        .into_raw()
                })
                .collect();
            let masks: Vec<Vec<u8>> = (1..=8)
                .map(|k| std::fs::read(dir.path().join(format!("masks/train_{k:06}.png"))).unwrap())
                .collect();
            (json, images, masks)
        };
        let (plain, plain_img, plain_mask) = run(None);
        let (photo, photo_img, photo_mask) = run(Some(tex.path().to_path_buf()));
        assert_eq!(plain["annotations"], photo["annotations"]);
        assert_eq!(plain_mask, photo_mask);
        assert!(plain["info"].get("photo_textures").is_none());
        assert_eq!(
            photo["info"]["photo_textures"],
            serde_json::json!(["brick", "noise"])
        );
        let changed = plain_img
            .iter()
            .zip(&photo_img)
            .filter(|(a, b)| a != b)
            .count();
        assert!(changed >= 3, "photo cells show in {changed} of 8 tiles");
        // A bad directory is a typed error, not a panic.
        let dir = tempfile::tempdir().unwrap();
        let err = export(&DatasetConfig {
            out: dir.path().to_path_buf(),
            count: 1,
            tile: 64,
            seed: 1,
            split: Split::Train,
            covers: Vec::new(),
            tiles_per_world: 1,
            textures: Some(dir.path().join("nope")),
        })
        .unwrap_err();
        assert!(matches!(err, DatasetError::Textures(_)), "{err}");
    }

    #[test]
    fn export_writes_tiles_masks_and_coco() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = DatasetConfig {
            out: dir.path().to_path_buf(),
            count: 6,
            tile: 64,
            seed: 1,
            split: Split::Train,
            covers: Vec::new(),
            tiles_per_world: 3,
            textures: None,
        };
        let (n, ann) = export(&cfg).unwrap();
        assert_eq!(n, 6);
        assert!(ann >= 1, "spacer-biased tiles carry annotations");
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("instances_train.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(json["images"].as_array().unwrap().len(), 6);
        let img = image::open(dir.path().join("images/train_000001.png")).unwrap();
        assert_eq!((img.width(), img.height()), (64, 64));
        let mask = image::open(dir.path().join("masks/train_000001.png"))
            .unwrap()
            .to_luma8();
        assert!(mask.pixels().all(|p| p.0[0] <= 2));
    }
}
