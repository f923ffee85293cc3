//! Synthetic two-view scenes for the geometry tests (exact or noisy, with outliers).

use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};

use crate::rng::Rng;

/// A two-view scene: the true relative pose, both K, and the correspondences.
pub struct Scene {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub k1: Matrix3<f64>,
    pub k2: Matrix3<f64>,
    /// Normalised image points (z = 1).
    pub y1: Vec<Vector3<f64>>,
    pub y2: Vec<Vector3<f64>>,
    /// Pixels.
    pub px1: Vec<Vector2<f64>>,
    pub px2: Vec<Vector2<f64>>,
    /// Which correspondences are true matches.
    pub inlier: Vec<bool>,
}

/// A random rotation of angle `angle` (radians) about a random axis.
pub fn random_rotation(rng: &mut Rng, angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(rng.unit_vector()), angle)
}

fn intrinsics(rng: &mut Rng) -> Matrix3<f64> {
    let f = rng.range(400.0, 1500.0);
    Matrix3::new(
        f,
        0.0,
        rng.range(300.0, 340.0),
        0.0,
        f * rng.range(0.98, 1.02),
        rng.range(220.0, 260.0),
        0.0,
        0.0,
        1.0,
    )
}

/// A scene of `n` correspondences. `kind`: 0 forward motion, 1 sideways, 2 an orbit about
/// the scene of up to 90 degrees, 3 an orbit with optical axes that do not meet. `noise_px` Gaussian pixel noise, `outliers` share of
/// correspondences replaced by random pixels.
pub fn random_scene(seed: u64, n: usize, kind: u8, noise_px: f64, outliers: f64) -> Scene {
    let mut rng = Rng::new(seed, 0x6e0);
    let k1 = intrinsics(&mut rng);
    let k2 = if rng.chance(0.5) { k1 } else { intrinsics(&mut rng) };
    let target = Vector3::new(0.0, 0.0, rng.range(4.0, 8.0));
    let (r2, c2) = match kind {
        0 => {
            let c =
                Vector3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), 1.0) * rng.range(0.3, 1.0);
            let angle = rng.range(0.0, 0.15);
            (random_rotation(&mut rng, angle), c)
        }
        1 => {
            let c =
                Vector3::new(1.0, rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)) * rng.range(0.3, 1.0);
            let angle = rng.range(0.0, 0.15);
            (random_rotation(&mut rng, angle), c)
        }
        3 => {
            // General: an orbit whose optical axes do not meet (a twist of 6 to 11 degrees),
            // as the shared-focal solvers need.
            let angle = rng.range(0.2, 1.0);
            let orbit = random_rotation(&mut rng, angle);
            let c = target + orbit * (-target);
            let twist = rng.range(0.1, 0.2);
            let r = random_rotation(&mut rng, twist) * orbit.inverse();
            (r, c)
        }
        _ => {
            // Orbit: rotate camera 1's centre about the target by up to 90 degrees, look back
            // at the target (world = camera 1 frame).
            let angle = rng.range(0.05, std::f64::consts::FRAC_PI_2);
            let orbit = random_rotation(&mut rng, angle);
            let c = target + orbit * (-target);
            // Camera 2 rotation: world-to-camera = orbit^T (looks at the target like cam 1),
            // with a small extra twist.
            let twist = rng.range(0.0, 0.1);
            let r = random_rotation(&mut rng, twist) * orbit.inverse();
            (r, c)
        }
    };
    let r = r2.into_inner();
    let t = -(r * c2);
    let mut scene = Scene {
        r,
        t,
        k1,
        k2,
        y1: Vec::with_capacity(n),
        y2: Vec::with_capacity(n),
        px1: Vec::with_capacity(n),
        px2: Vec::with_capacity(n),
        inlier: Vec::with_capacity(n),
    };
    let project = |k: &Matrix3<f64>, p: &Vector3<f64>| {
        let q = k * p;
        Vector2::new(q.x / q.z, q.y / q.z)
    };
    let unproject = |k: &Matrix3<f64>, u: &Vector2<f64>| {
        let y = k.try_inverse().unwrap_or_else(Matrix3::identity) * Vector3::new(u.x, u.y, 1.0);
        y / y.z
    };
    while scene.y1.len() < n {
        let p =
            target + Vector3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-2.0, 2.0));
        let q = r * p + t;
        if p.z < 0.5 || q.z < 0.5 {
            continue;
        }
        let mut u1 = project(&k1, &p);
        let mut u2 = project(&k2, &q);
        let outlier = rng.chance(outliers);
        if outlier {
            u2 = Vector2::new(rng.range(0.0, 640.0), rng.range(0.0, 480.0));
        }
        u1 += Vector2::new(rng.normal(), rng.normal()) * noise_px;
        u2 += Vector2::new(rng.normal(), rng.normal()) * noise_px;
        scene.y1.push(unproject(&k1, &u1));
        scene.y2.push(unproject(&k2, &u2));
        scene.px1.push(u1);
        scene.px2.push(u2);
        scene.inlier.push(!outlier);
    }
    scene
}
