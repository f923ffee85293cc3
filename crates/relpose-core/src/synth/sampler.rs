//! [`SceneSampler`]: random scenes with a rig of cameras ([`SynthScene`]), rendered into
//! pairs of views with exact ground truth ([`PairSample`]) or whole scans.

use std::sync::Arc;

use image::RgbImage;
use nalgebra::Vector3;
use rayon::prelude::*;

use super::world::{self, Appearance};
use super::{
    Family, RenderOptions, RigChoice, RigKind, Shot, SynthConfig, SynthError, TextureBank, World,
    photo, render, rig,
};
use crate::camera::Camera;
use crate::pose::RelativePose;
use crate::rng::Rng;

/// The most image bytes one [`SceneSampler::batch`] call returns (4 GiB): both RGB images of
/// every pair.
pub const MAX_BATCH_BYTES: u64 = 4 << 30;

/// What a sample is, for stratified evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleTag {
    /// The rig (and through it the family).
    pub rig: RigKind,
    /// Whether the surfaces carry texture (false: one albedo per surface, shading only).
    pub textured: bool,
    /// Distance between the two camera centres over the distance from camera A to the
    /// point both look at (dimensionless).
    pub baseline: f64,
    /// Metric distance between the centres in metres.
    pub baseline_m: f64,
    /// Angle of the relative rotation in degrees.
    pub rotation_deg: f64,
}

/// Two rendered views of one scene with exact ground truth.
#[derive(Debug, Clone)]
pub struct PairSample {
    /// The sample index.
    pub index: u64,
    /// First image (row-major RGB, `size.height` rows of `size.width` pixels).
    pub image_a: RgbImage,
    /// Second image.
    pub image_b: RgbImage,
    /// Camera of the first image (intrinsics for the output size).
    pub camera_a: Camera,
    /// Camera of the second image.
    pub camera_b: Camera,
    /// The relative pose from A to B (`x_b = R x_a + t`, `|t| = 1`).
    pub relative: RelativePose,
    /// Tag for stratification.
    pub tag: SampleTag,
}

/// A random scene with a rig of cameras, before rendering.
#[derive(Debug, Clone)]
pub struct SynthScene {
    /// What is rendered.
    pub world: World,
    /// The rig's cameras, each for its own original size.
    pub shots: Vec<Shot>,
    /// The point the cameras look at.
    pub target: Vector3<f64>,
    /// The rig.
    pub rig: RigKind,
    /// Whether the surfaces are textured.
    pub textured: bool,
    /// Exposure of the scene (gain, white balance, gamma), jittered per view.
    exposure: ([f32; 3], f32),
    /// Sensor noise level in 8-bit steps.
    noise_sigma: f32,
}

/// Makes [`PairSample`]s (and whole rigs of views for scans) from a [`SynthConfig`].
#[derive(Debug, Clone)]
pub struct SceneSampler {
    config: SynthConfig,
    bank: Arc<TextureBank>,
}

/// Stream ids of the random generator: samples and scans never share numbers.
const STREAM_SAMPLE: u64 = 0;
const STREAM_SCAN: u64 = 1 << 62;
const STREAM_PHOTO: u64 = 0x9E37_79B9_7F4A_7C15;
const STREAM_GLOSS: u64 = 0xC2B2_AE3D_27D4_EB4F;

impl SceneSampler {
    /// A sampler; builds the texture bank (procedural textures and the folder's photos).
    pub fn new(config: SynthConfig) -> Result<Self, SynthError> {
        config.validate()?;
        let bank = TextureBank::new(
            config.bank_seed,
            config.procedural_textures,
            config.textures_dir.as_deref(),
        )?;
        Ok(Self { config, bank: Arc::new(bank) })
    }

    /// A sampler reusing a texture bank built for the same `textures_dir`,
    /// `procedural_textures` and `bank_seed`.
    pub fn with_bank(config: SynthConfig, bank: Arc<TextureBank>) -> Result<Self, SynthError> {
        config.validate()?;
        if bank.textures.is_empty() {
            return Err(SynthError::Config {
                name: "bank",
                value: "0 textures".into(),
                reason: "needs at least one texture",
            });
        }
        Ok(Self { config, bank })
    }

    /// The settings.
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    /// The texture bank.
    pub fn bank(&self) -> &Arc<TextureBank> {
        &self.bank
    }

    fn pick_rig(&self, rng: &mut Rng) -> RigKind {
        let object = match self.config.family {
            Family::Object => true,
            Family::Free => false,
            Family::Forward => return RigKind::Forward,
            Family::Handheld => return RigKind::Handheld,
            Family::Mixed => rng.chance(0.5),
        };
        if !object {
            return RigKind::Free;
        }
        match self.config.rig {
            RigChoice::Dtu49 => RigKind::Dtu49,
            RigChoice::Dtu64 => RigKind::Dtu64,
            RigChoice::Ring => RigKind::Ring,
            RigChoice::Cap => RigKind::Cap,
            RigChoice::Random => {
                let x = rng.f64();
                if x < 0.45 {
                    RigKind::Cap
                } else if x < 0.65 {
                    RigKind::Dtu49
                } else if x < 0.75 {
                    RigKind::Dtu64
                } else {
                    RigKind::Ring
                }
            }
        }
    }

    /// Builds a scene of rig `rig` with `views` cameras (the DTU rigs always have 49 or 64,
    /// the ring has `views` cameras around the full circle).
    fn build(&self, rng: &mut Rng, rig: RigKind, views: usize) -> Result<SynthScene, SynthError> {
        let textured = !rng.chance(self.config.textureless_share);
        let single_albedo =
            (!textured && rng.chance(0.5)).then(|| [0, 1, 2].map(|_| rng.range(0.35, 0.85) as f32));
        let look = Appearance {
            bank: &self.bank,
            textured,
            photo_share: self.config.photo_share,
            single_albedo,
        };
        let (world, shots, target) = match rig {
            RigKind::Dtu49 | RigKind::Dtu64 => {
                let dtu = rig::dtu_rig()?;
                let n = if rig == RigKind::Dtu49 { 49 } else { 64 };
                let radius = rng.range(90.0, 150.0);
                let target = dtu.target + rng.unit_vector() * (radius * 0.1);
                let world = world::object_world(
                    rng,
                    &look,
                    &target,
                    &dtu.up,
                    &dtu.towards_cameras,
                    radius,
                    true,
                    1e-3,
                );
                let shots = dtu.cameras[..n]
                    .iter()
                    .map(|&camera| Shot { camera, size: crate::datasets::dtu::CALIBRATION_SIZE })
                    .collect();
                (world, shots, target)
            }
            RigKind::Ring => {
                let up = Vector3::z();
                let target = Vector3::zeros();
                let radius = rng.range(60.0, 150.0);
                let towards = Vector3::new(1.0, 0.0, 0.5).normalize();
                let world =
                    world::object_world(rng, &look, &target, &up, &towards, radius, false, 1e-3);
                let shots = rig::ring(rng, &target, &up, radius, views.max(2))?;
                (world, shots, target)
            }
            RigKind::Cap => {
                let up = Vector3::z();
                let target = Vector3::zeros();
                let radius = rng.range(60.0, 150.0);
                let az = rng.range(0.0, std::f64::consts::TAU);
                let towards = Vector3::new(az.cos(), az.sin(), 0.6).normalize();
                let world =
                    world::object_world(rng, &look, &target, &up, &towards, radius, true, 1e-3);
                let spread = if views <= 2 { rng.range(0.1, 0.7) } else { 0.6 };
                let shots = rig::cap(rng, &target, &up, &towards, radius, views.max(2), spread)?;
                (world, shots, target)
            }
            RigKind::Free | RigKind::Forward | RigKind::Handheld => {
                let place = match rig {
                    RigKind::Forward => rig::forward,
                    RigKind::Handheld => rig::handheld,
                    _ => rig::free,
                };
                let mut last = None;
                let mut result = None;
                for _ in 0..5 {
                    let (world, space) = world::free_world(rng, &look);
                    match place(rng, &world, &space, views.max(2)) {
                        Ok((shots, target)) => {
                            result = Some((world, shots, target));
                            break;
                        }
                        Err(e) => last = Some(e),
                    }
                }
                match result {
                    Some(r) => r,
                    None => {
                        return Err(last.unwrap_or(SynthError::Rig {
                            message: "free-motion rig failed".into(),
                        }));
                    }
                }
            }
        };
        let mut world = world;
        if self.config.specular {
            // its own stream, keyed by the main stream's next number (not drawn from it)
            let key = rng.clone().next_u64();
            world.gloss = Some(world::Gloss {
                seed: Rng::new(self.config.seed ^ STREAM_GLOSS, key).next_u64(),
            });
        }
        let wb = [rng.range(0.85, 1.15) as f32, 1.0, rng.range(0.85, 1.15) as f32];
        // Expose a mid-grey surface half lit to about mid-grey, then jitter.
        let typical = world.ambient + 0.5 * world.light;
        let exposure = (rng.log_range(0.55, 1.0) / f64::from(typical)) as f32;
        let gamma = rng.range(0.8, 1.3) as f32;
        let noise_sigma = if self.config.noise { rng.range(0.0, 4.0) as f32 } else { 0.0 };
        Ok(SynthScene {
            world,
            shots,
            target,
            rig,
            textured,
            exposure: (wb.map(|c| c * exposure), gamma),
            noise_sigma,
        })
    }

    fn render_options(&self, scene: &SynthScene, rng: &mut Rng) -> RenderOptions {
        let jitter = rng.range(0.92, 1.08) as f32;
        RenderOptions {
            supersample: self.config.supersample,
            gain: scene.exposure.0.map(|g| g * jitter),
            gamma: scene.exposure.1,
            noise_sigma: scene.noise_sigma,
            noise_seed: rng.next_u64(),
        }
    }

    /// Renders one view of a scene at the output size; returns the image and the camera for
    /// that size.
    pub fn render_view(
        &self,
        scene: &SynthScene,
        view: usize,
        rng: &mut Rng,
    ) -> Result<(RgbImage, Camera), SynthError> {
        let shot = scene.shots.get(view).ok_or_else(|| SynthError::Config {
            name: "view",
            value: view.to_string(),
            reason: "is not a camera of the scene",
        })?;
        let camera = shot.camera_for(self.config.size);
        let opts = self.render_options(scene, rng);
        let image = render(&scene.world, &self.bank, &camera, self.config.size, &opts);
        if !self.config.photo_effects {
            return Ok((image, camera));
        }
        // its own stream, keyed by the view's noise seed (drawn above either way)
        let mut own = Rng::new(self.config.seed ^ STREAM_PHOTO, opts.noise_seed);
        Ok((photo::PhotoEffects::draw(&mut own).apply(image), camera))
    }

    /// The scene and the two views of sample `index` (no rendering).
    pub fn sample_scene(&self, index: u64) -> Result<(SynthScene, usize, usize), SynthError> {
        // A free-motion scene can (rarely) offer no two cameras that see a common point:
        // then the sample is drawn again from a second stream, deterministically.
        let mut last_error = None;
        for attempt in 0..4u64 {
            let mut rng = Rng::new(self.config.seed, STREAM_SAMPLE ^ index ^ (attempt << 56));
            match self.sample_scene_with(&mut rng) {
                Ok(found) => return Ok(found),
                Err(SynthError::Rig { message }) => last_error = Some(SynthError::Rig { message }),
                Err(e) => return Err(e),
            }
        }
        Err(last_error
            .unwrap_or(SynthError::Rig { message: format!("sample {index} could not be drawn") }))
    }

    fn sample_scene_with(&self, rng: &mut Rng) -> Result<(SynthScene, usize, usize), SynthError> {
        let rig = self.pick_rig(rng);
        let views = if rig == RigKind::Ring { 16 + rng.below(33) } else { 2 };
        let scene = self.build(rng, rig, views)?;
        let n = scene.shots.len();
        let (a, b) = match rig {
            RigKind::Dtu49 | RigKind::Dtu64 => {
                // Any other position whose viewing direction is within 45 degrees of A's.
                let a = rng.below(n);
                let dir = |i: usize| (scene.shots[i].camera.center() - scene.target).normalize();
                let near: Vec<usize> = (0..n)
                    .filter(|&i| i != a && dir(i).dot(&dir(a)) > 45f64.to_radians().cos())
                    .collect();
                let b = match rng.pick(&near) {
                    Some(&b) => b,
                    None => (a + 1) % n,
                };
                (a, b)
            }
            RigKind::Ring => {
                let a = rng.below(n);
                let max_step = (n / 8).max(1);
                let step = 1 + rng.below(max_step);
                (a, (a + if rng.chance(0.5) { step } else { n - step }) % n)
            }
            RigKind::Cap | RigKind::Free | RigKind::Forward | RigKind::Handheld => (0, 1),
        };
        Ok((scene, a, b))
    }

    /// Sample `index`: deterministic in the seed and the index.
    pub fn sample(&self, index: u64) -> Result<PairSample, SynthError> {
        let (scene, a, b) = self.sample_scene(index)?;
        let mut rng = Rng::new(self.config.seed ^ 0xA5A5_A5A5, STREAM_SAMPLE ^ index);
        let (image_a, camera_a) = self.render_view(&scene, a, &mut rng)?;
        let (image_b, camera_b) = self.render_view(&scene, b, &mut rng)?;
        let relative = RelativePose::between(&camera_a.pose, &camera_b.pose)?;
        let distance = (camera_a.center() - camera_b.center()).norm();
        let view_distance = (scene.target - camera_a.center()).norm().max(1e-12);
        let tag = SampleTag {
            rig: scene.rig,
            textured: scene.textured,
            baseline: distance / view_distance,
            baseline_m: distance * scene.world.metres_per_unit,
            rotation_deg: relative.rotation_angle_deg(),
        };
        Ok(PairSample { index, image_a, image_b, camera_a, camera_b, relative, tag })
    }

    /// Samples `start..start + count`, rendered in parallel, in index order. The images of a
    /// batch may take at most [`MAX_BATCH_BYTES`]; the last index, `start + count - 1`, must not pass `u64::MAX`.
    pub fn batch(&self, start: u64, count: usize) -> Result<Vec<PairSample>, SynthError> {
        let size = self.config.size;
        let bytes = (count as u64)
            .saturating_mul(2 * 3)
            .saturating_mul(u64::from(size.width) * u64::from(size.height));
        if bytes > MAX_BATCH_BYTES {
            return Err(SynthError::BatchTooLarge { count, size, bytes });
        }
        if count > 0 && start.checked_add(count as u64 - 1).is_none() {
            return Err(SynthError::Config {
                name: "start",
                value: start.to_string(),
                reason: "start + count - 1 passes the largest sample index (2^64 - 1)",
            });
        }
        (0..count as u64).into_par_iter().map(|i| self.sample(start + i)).collect()
    }

    /// A whole rig of views of one scene (for writing a scan): the DTU rigs' 49 or 64
    /// positions, a 49-camera ring, 49 cameras on a cap, or 49 free-motion cameras that all
    /// see one point. Deterministic in the seed and `index`.
    pub fn scan(&self, rig: RigKind, index: u64) -> Result<SynthScene, SynthError> {
        let mut rng = Rng::new(self.config.seed, STREAM_SCAN ^ index);
        let views = match rig {
            RigKind::Dtu64 => 64,
            _ => 49,
        };
        self.build(&mut rng, rig, views)
    }

    /// Renders every view of a scan scene at the output size, in parallel (all images are
    /// held at once: [`Self::render_scan_view`] renders one).
    pub fn render_scan(
        &self,
        scene: &SynthScene,
        index: u64,
    ) -> Result<Vec<(RgbImage, Camera)>, SynthError> {
        (0..scene.shots.len())
            .into_par_iter()
            .map(|view| self.render_scan_view(scene, index, view))
            .collect()
    }

    /// Renders view `view` of scan scene `index` at the output size (the pixels
    /// [`Self::render_scan`] gives for it).
    pub fn render_scan_view(
        &self,
        scene: &SynthScene,
        index: u64,
        view: usize,
    ) -> Result<(RgbImage, Camera), SynthError> {
        let mut rng =
            Rng::new(self.config.seed ^ 0x5CA7, STREAM_SCAN ^ index ^ ((view as u64) << 32));
        self.render_view(scene, view, &mut rng)
    }
}
