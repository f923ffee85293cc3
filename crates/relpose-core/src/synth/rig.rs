//! Camera rigs: the real DTU robot positions, a Middlebury-like ring, random sphere caps
//! around an object, and free motion through a room or street.
//!
//! Every rig yields [`Shot`]s: a camera for its own original image size. A renderer then
//! squashes it to the output size per axis (`Camera::resized`), as the paper does when it
//! resizes DTU's 1600x1200 images to 227x227.

use std::sync::OnceLock;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::SynthError;
use super::shape::Ray;
use super::world::{FreeSpace, World, v3};
use crate::camera::{Camera, ImageSize};
use crate::datasets::dtu::CALIBRATION_SIZE;
use crate::pose::Pose;
use crate::rng::Rng;

/// A camera with the image size its intrinsics are for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shot {
    /// The camera.
    pub camera: Camera,
    /// The original image size.
    pub size: ImageSize,
}

impl Shot {
    /// The camera for an image resized (per axis) to `size`.
    pub fn camera_for(&self, size: ImageSize) -> Camera {
        if size == self.size { self.camera } else { self.camera.resized(self.size, size) }
    }
}

/// The DTU rig's geometry: its 64 cameras, the point all optical axes pass closest to,
/// the world up direction, and the mean unit direction from that point to the cameras.
#[derive(Debug, Clone)]
pub struct DtuRig {
    /// Cameras of positions 1-64 for 1600x1200 images.
    pub cameras: Vec<Camera>,
    /// Least-squares intersection of the optical axes (the object centre).
    pub target: Vector3<f64>,
    /// World up (perpendicular to the cameras' image x axes).
    pub up: Vector3<f64>,
    /// Mean unit direction from the target towards the cameras.
    pub towards_cameras: Vector3<f64>,
}

fn build_dtu_rig() -> Result<DtuRig, SynthError> {
    let scene = crate::datasets::dtu::bundled_rig(64)
        .map_err(|e| SynthError::Rig { message: e.to_string() })?;
    let target = crate::camera::common_focus(scene.views.iter().map(|v| &v.camera))
        .ok_or(SynthError::Rig { message: "DTU optical axes are parallel".into() })?;
    let cameras: Vec<Camera> = scene.views.into_iter().map(|v| v.camera).collect();
    let mut down = Vector3::zeros();
    let mut sideways = Matrix3::zeros();
    for cam in &cameras {
        let x = cam.pose.rotation.inverse() * Vector3::x();
        sideways += x * x.transpose();
        down += cam.pose.rotation.inverse() * Vector3::y();
    }
    // Up is the direction most perpendicular to every camera's image x axis (the robot
    // keeps the images level), signed like minus the mean image y axis.
    let eig = sideways.symmetric_eigen();
    let mut k = 0;
    for i in 1..3 {
        if eig.eigenvalues[i] < eig.eigenvalues[k] {
            k = i;
        }
    }
    let mut up: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    if up.dot(&down) > 0.0 {
        up = -up;
    }
    let towards: Vector3<f64> = cameras.iter().map(|c| (c.center() - target).normalize()).sum();
    Ok(DtuRig { cameras, target, up, towards_cameras: towards.normalize() })
}

/// The bundled DTU rig (parsed once).
pub fn dtu_rig() -> Result<&'static DtuRig, SynthError> {
    static RIG: OnceLock<Result<DtuRig, String>> = OnceLock::new();
    RIG.get_or_init(|| build_dtu_rig().map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|message| SynthError::Rig { message: message.clone() })
}

/// The pose of a camera at `centre` looking at `target`, image y pointing along `-up`
/// as far as possible, then rolled by `roll` radians about the optical axis.
pub fn look_at(
    centre: &Vector3<f64>,
    target: &Vector3<f64>,
    up: &Vector3<f64>,
    roll: f64,
) -> Result<Pose, SynthError> {
    let z = target - centre;
    if z.norm() < 1e-12 {
        return Err(SynthError::Rig { message: "camera centre coincides with its target".into() });
    }
    let z = z.normalize();
    let mut x = z.cross(up);
    if x.norm() < 1e-6 {
        x = z.cross(&Vector3::new(up.y, up.z, up.x));
    }
    let x0 = x.normalize();
    let y0 = z.cross(&x0);
    let (s, c) = roll.sin_cos();
    let x = x0 * c + y0 * s;
    let y = z.cross(&x);
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let rotation = UnitQuaternion::from_matrix(&r);
    Ok(Pose::from_center(rotation, centre))
}

/// Intrinsics with focal `focal` (pixels), principal point near the centre of `size`.
pub fn intrinsics(rng: &mut Rng, size: ImageSize, focal: f64, aspect_jitter: f64) -> Matrix3<f64> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let fy = focal * (1.0 + aspect_jitter * rng.range(-1.0, 1.0));
    let cx = (w - 1.0) / 2.0 + w * rng.range(-0.02, 0.02);
    let cy = (h - 1.0) / 2.0 + h * rng.range(-0.02, 0.02);
    Matrix3::new(focal, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
}

/// A random original image size, as users' cameras have.
pub fn random_size(rng: &mut Rng) -> ImageSize {
    const SIZES: [ImageSize; 7] = [
        ImageSize::new(1600, 1200),
        ImageSize::new(640, 480),
        ImageSize::new(1920, 1080),
        ImageSize::new(1280, 960),
        ImageSize::new(1024, 1024),
        ImageSize::new(1200, 1600),
        ImageSize::new(1500, 1000),
    ];
    *rng.pick(&SIZES).unwrap_or(&CALIBRATION_SIZE)
}

/// A random roll: mostly small, sometimes a quarter or half turn (the dino ring has both).
pub fn random_roll(rng: &mut Rng, big_share: f64, jitter_deg: f64) -> f64 {
    let base: f64 =
        if rng.chance(big_share) { *rng.pick(&[90.0, 180.0, -90.0]).unwrap_or(&0.0) } else { 0.0 };
    (base + rng.range(-jitter_deg, jitter_deg)).to_radians()
}

fn shot(pose: Pose, k: Matrix3<f64>, size: ImageSize) -> Result<Shot, SynthError> {
    let camera = Camera::new(k, pose).map_err(|e| SynthError::Rig { message: e.to_string() })?;
    Ok(Shot { camera, size })
}

/// The Middlebury-like ring: `count` cameras on a horizontal circle around `target` at
/// elevation 10-40 degrees, focal 5.2x the width of 640x480 images, with one rig roll of
/// 0, 90, 180 or -90 degrees (plus jitter). `radius` is the object group's radius.
pub fn ring(
    rng: &mut Rng,
    target: &Vector3<f64>,
    up: &Vector3<f64>,
    radius: f64,
    count: usize,
) -> Result<Vec<Shot>, SynthError> {
    let size = ImageSize::new(640, 480);
    let focal = 5.2 * 640.0 * rng.range(0.95, 1.05);
    let half_fov = (240.0 / focal).atan();
    let distance = radius / half_fov.tan() * rng.range(1.0, 1.4);
    let elevation = rng.range(10.0f64, 40.0).to_radians();
    let roll =
        if rng.chance(0.5) { 0.0 } else { *rng.pick(&[90.0f64, 180.0, -90.0]).unwrap_or(&0.0) };
    let start = rng.range(0.0, std::f64::consts::TAU);
    let frame_x = up.cross(&Vector3::new(up.y, up.z, up.x)).normalize();
    let frame_y = up.cross(&frame_x);
    (0..count)
        .map(|i| {
            let a = start + std::f64::consts::TAU * i as f64 / count as f64;
            let dir =
                (frame_x * a.cos() + frame_y * a.sin()) * elevation.cos() + up * elevation.sin();
            let centre = target + dir * distance;
            let jitter = rng.range(-3.0, 3.0);
            let pose = look_at(&centre, target, up, (roll + jitter).to_radians())?;
            shot(pose, intrinsics(rng, size, focal, 0.0), size)
        })
        .collect()
}

/// `count` cameras on a sphere cap around `target`: a random lens and image size per rig,
/// distances that make the group fill the view, azimuths within `spread` radians of a
/// base direction (`towards`), elevations 5-60 degrees.
pub fn cap(
    rng: &mut Rng,
    target: &Vector3<f64>,
    up: &Vector3<f64>,
    towards: &Vector3<f64>,
    radius: f64,
    count: usize,
    spread: f64,
) -> Result<Vec<Shot>, SynthError> {
    let size = random_size(rng);
    let focal = f64::from(size.width.max(size.height)) * rng.log_range(0.6, 3.0);
    let half_fov = (f64::from(size.width.min(size.height)) / 2.0 / focal).atan();
    let base = towards - up * towards.dot(up);
    let base = if base.norm() < 1e-6 { up.cross(&Vector3::new(up.y, up.z, up.x)) } else { base };
    let base = base.normalize();
    let side = up.cross(&base);
    let rig_roll = random_roll(rng, 0.2, 0.0);
    (0..count)
        .map(|_| {
            let distance = radius / half_fov.tan() * rng.range(0.9, 1.6);
            let az = rng.range(-spread, spread);
            let el = rng.range(5.0f64, 60.0).to_radians();
            let dir = (base * az.cos() + side * az.sin()) * el.cos() + up * el.sin();
            let centre = target + dir * distance;
            let aim = target + rng.unit_vector() * (radius * rng.range(0.0, 0.3));
            let pose =
                look_at(&centre, &aim, up, rig_roll + rng.range(-12.0f64, 12.0).to_radians())?;
            shot(pose, intrinsics(rng, size, focal, 0.01), size)
        })
        .collect()
}

/// The point a ray from `from` towards `dir` first hits, if any.
fn first_hit(world: &World, from: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Vector3<f64>> {
    let ray = Ray { o: v3(from), d: v3(dir) };
    world.trace(&ray, 1e-3).map(|(_, h)| from + dir * f64::from(h.s))
}

/// Whether `point` is visible from `from` (nothing in between).
fn visible(world: &World, from: &Vector3<f64>, point: &Vector3<f64>) -> bool {
    let d = point - from;
    match first_hit(world, from, &d) {
        Some(p) => (p - from).norm() >= d.norm() * 0.98,
        None => true,
    }
}

fn inside(space: &FreeSpace, p: &Vector3<f64>) -> bool {
    (0..3).all(|i| p[i] >= space.min[i] && p[i] <= space.max[i])
}

/// Whether a point is outside every object of the world (by bounding spheres).
fn clear(world: &World, p: &Vector3<f64>, margin: f64) -> bool {
    world.surfaces.iter().all(|s| match s.shape {
        super::shape::Shape::Quad { .. } => true,
        _ => {
            let (c, r) = s.shape.bounding_sphere();
            (v3(p) - c).norm() > r + margin as f32
        }
    })
}

fn random_free_centre(rng: &mut Rng, world: &World, space: &FreeSpace) -> Vector3<f64> {
    let mut p = Vector3::zeros();
    for _ in 0..50 {
        p = Vector3::new(
            rng.range(space.min.x, space.max.x),
            rng.range(space.min.y, space.max.y),
            rng.range(space.min.z, space.max.z),
        );
        if clear(world, &p, 0.2) {
            break;
        }
    }
    p
}

/// Free motion: `count` cameras in `space`, each seeing a common surface point; the first
/// looks along a random direction, the others are moved by baselines from a few percent
/// to 80 % of the viewing distance and turned freely (the point anywhere in their view).
/// Returns the cameras and the common point.
pub fn free(
    rng: &mut Rng,
    world: &World,
    space: &FreeSpace,
    count: usize,
) -> Result<(Vec<Shot>, Vector3<f64>), SynthError> {
    let (size, focal, half_fov) = lens(rng, 0.5, 1.5);
    let up = world.up;
    for _attempt in 0..30 {
        // Look at something at least 1.5 m away: a view filled by one nearby box is a
        // single plane, which pose estimation cannot tell apart from others.
        let Some(FirstView { first, target, distance, .. }) =
            first_view(rng, world, space, (-25.0, 15.0), 1.5)
        else {
            continue;
        };
        let mut shots = Vec::with_capacity(count);
        let mut ok = true;
        for i in 0..count {
            let centre = if i == 0 {
                first
            } else {
                let mut found = None;
                for _ in 0..30 {
                    let b = distance * rng.log_range(0.04, 0.8);
                    let mut step = rng.unit_vector();
                    step.z *= 0.3;
                    let c = first + step.normalize() * b;
                    if inside(space, &c) && clear(world, &c, 0.2) && visible(world, &c, &target) {
                        found = Some(c);
                        break;
                    }
                }
                match found {
                    Some(c) => c,
                    None => {
                        ok = false;
                        break;
                    }
                }
            };
            // Aim so that the target lands in the central half of the view (now and then
            // anywhere in the central 80 %).
            let d = (target - centre).norm();
            let reach = if rng.chance(0.2) { 0.8 } else { 0.5 };
            let offset = rng.unit_vector() * (d * (half_fov * reach).tan() * rng.range(0.0, 1.0));
            let roll = random_roll(rng, 0.1, 15.0);
            let pose = look_at(&centre, &(target + offset), &up, roll)?;
            shots.push(shot(pose, intrinsics(rng, size, focal, 0.01), size)?);
        }
        if ok {
            return Ok((shots, target));
        }
    }
    Err(SynthError::Rig {
        message: format!(
            "no {count} free-motion cameras seeing a common point were found in 30 tries"
        ),
    })
}

/// Forward or backward motion through a room or street, as a car or a walker moves: the
/// first camera looks roughly along the ground (pitch -12 to +6 degrees) at a surface at
/// least 3 m away; the others stand on the line of its heading, forward or backward by up to
/// half the viewing distance in all (a little sideways and vertical drift), each turned by up
/// to 15 degrees of yaw (at most half the half field of view) and 3 of pitch. Lenses are
/// wider than [`free`]'s (focal 0.35-1.2x the long side), as dashboard and phone cameras are.
/// Every camera sees the common point inside the central 90 % of its view. Returns the
/// cameras and the common point.
pub fn forward(
    rng: &mut Rng,
    world: &World,
    space: &FreeSpace,
    count: usize,
) -> Result<(Vec<Shot>, Vector3<f64>), SynthError> {
    let (size, focal, half_fov) = lens(rng, 0.35, 1.2);
    let up = world.up;
    for _attempt in 0..40 {
        let Some(FirstView { first, heading, pitch, target, distance }) =
            first_view(rng, world, space, (-12.0, 6.0), 3.0)
        else {
            continue;
        };
        let flat = Vector3::new(heading.cos(), heading.sin(), 0.0);
        let side = up.cross(&flat);
        let span = distance * rng.log_range(0.03, 0.5) * if rng.chance(0.5) { 1.0 } else { -1.0 };
        let drift = (rng.range(-0.15, 0.15), rng.range(-0.03, 0.03));
        let mut shots = Vec::with_capacity(count);
        for i in 0..count {
            let f = if count > 1 { i as f64 / (count - 1) as f64 } else { 0.0 };
            let centre = first + (flat + side * drift.0 + up * drift.1) * (span * f);
            let (yaw, tilt) = if i == 0 {
                (0.0, 0.0)
            } else {
                let turn = 15f64.to_radians().min(half_fov * 0.5);
                (rng.range(-turn, turn), rng.range(-3.0f64, 3.0).to_radians())
            };
            let view = heading_dir(heading + yaw, pitch + tilt);
            let to_target = target - centre;
            let sees = inside(space, &centre)
                && clear(world, &centre, 0.2)
                && visible(world, &centre, &target)
                && to_target.norm() > 0.5
                && view.angle(&to_target) < half_fov * 0.9;
            if !sees {
                break;
            }
            let roll = rng.range(-2.0f64, 2.0).to_radians();
            let pose = look_at(&centre, &(centre + view), &up, roll)?;
            shots.push(shot(pose, intrinsics(rng, size, focal, 0.01), size)?);
        }
        if shots.len() == count {
            return Ok((shots, target));
        }
    }
    Err(SynthError::Rig {
        message: format!(
            "no {count} forward-motion cameras seeing a common point were found in 40 tries"
        ),
    })
}

/// Hand-held shots: cameras a few millimetres to a few percent of the viewing distance apart
/// (0.5-5 %), turned freely (up to about 30 degrees, roll up to 10), as a person turns a
/// phone on the spot; the common point anywhere in the central 70 % of every view. Mostly
/// rotation with a small, badly conditioned translation. Returns the cameras and the point.
pub fn handheld(
    rng: &mut Rng,
    world: &World,
    space: &FreeSpace,
    count: usize,
) -> Result<(Vec<Shot>, Vector3<f64>), SynthError> {
    let (size, focal, half_fov) = lens(rng, 0.45, 1.5);
    let up = world.up;
    for _attempt in 0..30 {
        let Some(FirstView { first, target, distance, .. }) =
            first_view(rng, world, space, (-25.0, 15.0), 1.0)
        else {
            continue;
        };
        let mut shots = Vec::with_capacity(count);
        for i in 0..count {
            let centre = if i == 0 {
                first
            } else {
                first + rng.unit_vector() * (distance * rng.log_range(0.005, 0.05))
            };
            if !(inside(space, &centre)
                && clear(world, &centre, 0.1)
                && visible(world, &centre, &target))
            {
                break;
            }
            let d = (target - centre).norm();
            let offset = rng.unit_vector() * (d * (half_fov * 0.7).tan() * rng.range(0.0, 1.0));
            let roll = rng.range(-10.0f64, 10.0).to_radians();
            let pose = look_at(&centre, &(target + offset), &up, roll)?;
            shots.push(shot(pose, intrinsics(rng, size, focal, 0.01), size)?);
        }
        if shots.len() == count {
            return Ok((shots, target));
        }
    }
    Err(SynthError::Rig {
        message: format!(
            "no {count} hand-held cameras seeing a common point were found in 30 tries"
        ),
    })
}

/// The first camera of a free-world rig: where it stands, where it looks, and the surface
/// point on its optical axis.
struct FirstView {
    first: Vector3<f64>,
    heading: f64,
    pitch: f64,
    target: Vector3<f64>,
    distance: f64,
}

/// A random free centre looking along a random heading and a pitch in `pitch_deg`; `None`
/// when its axis hits nothing or hits a surface nearer than `min_distance`.
fn first_view(
    rng: &mut Rng,
    world: &World,
    space: &FreeSpace,
    pitch_deg: (f64, f64),
    min_distance: f64,
) -> Option<FirstView> {
    let first = random_free_centre(rng, world, space);
    let heading = rng.range(0.0, std::f64::consts::TAU);
    let pitch = rng.range(pitch_deg.0, pitch_deg.1).to_radians();
    let target = first_hit(world, &first, &heading_dir(heading, pitch))?;
    let distance = (target - first).norm();
    (distance >= min_distance).then_some(FirstView { first, heading, pitch, target, distance })
}

/// A random image size and focal length (`lo`-`hi` times the long side, log-uniform), and
/// the half field of view across the short side.
fn lens(rng: &mut Rng, lo: f64, hi: f64) -> (ImageSize, f64, f64) {
    let size = random_size(rng);
    let focal = f64::from(size.width.max(size.height)) * rng.log_range(lo, hi);
    let half_fov = (f64::from(size.width.min(size.height)) / 2.0 / focal).atan();
    (size, focal, half_fov)
}

/// Unit direction of a heading (radians about z, from +x) and a pitch (radians up).
fn heading_dir(heading: f64, pitch: f64) -> Vector3<f64> {
    Vector3::new(heading.cos() * pitch.cos(), heading.sin() * pitch.cos(), pitch.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dtu_rig_matches_the_paper_geometry() {
        let rig = dtu_rig().unwrap();
        assert_eq!(rig.cameras.len(), 64);
        // Every camera sees the target 425-935 mm in front of it, near the image centre.
        for cam in &rig.cameras {
            let depth = cam.pose.apply(&rig.target).z;
            assert!((425.0..935.0).contains(&depth), "depth {depth}");
            let p = cam.project(&rig.target).unwrap();
            assert!(p.x > 200.0 && p.x < 1400.0 && p.y > 150.0 && p.y < 1050.0, "{p}");
        }
        assert!(rig.up.dot(&rig.towards_cameras) > 0.0, "cameras are above the table");
    }

    #[test]
    fn look_at_puts_the_target_on_the_axis() {
        let c = Vector3::new(1.0, 2.0, 3.0);
        let t = Vector3::new(-2.0, 0.5, 1.0);
        for roll in [0.0, 1.0, std::f64::consts::PI] {
            let pose = look_at(&c, &t, &Vector3::z(), roll).unwrap();
            let x = pose.apply(&t);
            assert!(x.x.abs() < 1e-9 && x.y.abs() < 1e-9 && x.z > 0.0);
            assert!((pose.center() - c).norm() < 1e-9);
        }
        // Without roll, world up points up in the image (negative y).
        let pose = look_at(&c, &t, &Vector3::z(), 0.0).unwrap();
        let above = pose.apply(&(t + Vector3::z()));
        assert!(above.y < 0.0);
    }
}
