//! Ray casting with supersampling: one ray per sub-pixel through the camera's exact
//! intrinsics, nearest hit over all surfaces, Lambertian shading, box-filtered to the
//! pixel, then exposure, gamma and optional sensor noise.

use image::RgbImage;
use rayon::prelude::*;

use super::rng::hash64;
use super::shape::{Ray, V3};
use super::texture::TextureBank;
use super::world::World;
use crate::camera::{Camera, ImageSize};

/// How an image is exposed and filtered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Sub-pixels per axis (2 means 2x2 rays per pixel).
    pub supersample: u32,
    /// Per-channel gain applied before the tone curve.
    pub gain: [f32; 3],
    /// Output gamma (`out = in^(1/gamma)`).
    pub gamma: f32,
    /// Standard deviation of the sensor noise in 8-bit levels (0 for none).
    pub noise_sigma: f32,
    /// Seed of the sensor noise.
    pub noise_seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { supersample: 2, gain: [1.0; 3], gamma: 1.0, noise_sigma: 0.0, noise_seed: 0 }
    }
}

/// A camera prepared for ray generation.
struct RayCamera {
    origin: V3,
    /// Columns of R^T (camera axes in world coordinates).
    axes: [V3; 3],
    fx: f32,
    fy: f32,
    skew: f32,
    cx: f32,
    cy: f32,
}

impl RayCamera {
    fn new(camera: &Camera) -> Self {
        let r = camera.pose.rotation_matrix();
        let c = camera.center();
        let axis = |i: usize| V3::new(r[(i, 0)] as f32, r[(i, 1)] as f32, r[(i, 2)] as f32);
        Self {
            origin: V3::new(c.x as f32, c.y as f32, c.z as f32),
            axes: [axis(0), axis(1), axis(2)],
            fx: camera.k[(0, 0)] as f32,
            fy: camera.k[(1, 1)] as f32,
            skew: camera.k[(0, 1)] as f32,
            cx: camera.k[(0, 2)] as f32,
            cy: camera.k[(1, 2)] as f32,
        }
    }

    /// The ray through pixel position `(u, v)`, with camera-z component 1.
    #[inline]
    fn ray(&self, u: f32, v: f32) -> Ray {
        let y = (v - self.cy) / self.fy;
        let x = (u - self.cx - self.skew * y) / self.fx;
        Ray { o: self.origin, d: self.axes[0] * x + self.axes[1] * y + self.axes[2] }
    }
}

/// Surfaces that can be seen at all by a camera (bounding sphere not wholly behind it).
fn visible_surfaces(world: &World, cam: &RayCamera) -> Vec<usize> {
    world
        .surfaces
        .iter()
        .enumerate()
        .filter(|(_, s)| {
            let (c, r) = s.shape.bounding_sphere();
            cam.axes[2].dot(&(c - cam.origin)) + r > 0.0
        })
        .map(|(i, _)| i)
        .collect()
}

/// Linear colour of one ray.
#[inline]
fn shade(world: &World, bank: &TextureBank, ray: &Ray, visible: &[usize], pixel_angle: f32) -> [f32; 3] {
    let Some((i, hit)) = world.trace_subset(ray, 1e-4, f32::INFINITY, visible.iter().copied()) else {
        return world.background;
    };
    let surface = &world.surfaces[i];
    let m = &surface.material;
    let d_len = ray.d.norm();
    let mut n = hit.normal;
    let mut cos_view = n.dot(&ray.d) / d_len;
    if cos_view > 0.0 {
        n = -n;
    } else {
        cos_view = -cos_view;
    }
    let albedo = match m.texture {
        None => m.tint,
        Some(t) => {
            let [c, s] = m.rotation;
            let u = (c * hit.uv[0] - s * hit.uv[1]) * m.texels_per_unit + m.offset[0];
            let v = (s * hit.uv[0] + c * hit.uv[1]) * m.texels_per_unit + m.offset[1];
            let footprint = hit.s * d_len * pixel_angle / cos_view.max(0.3) * m.texels_per_unit;
            let a = bank.textures[t].sample(u, v, footprint);
            [a[0] * m.tint[0], a[1] * m.tint[1], a[2] * m.tint[2]]
        }
    };
    let lambert = n.dot(&world.light_dir).max(0.0);
    let e = world.ambient + world.light * lambert;
    [albedo[0] * e, albedo[1] * e, albedo[2] * e]
}

/// Entries of the tone curve lookup table (linear value in [0, 1.5) to 8 bits).
const TONE_STEPS: usize = 2048;
const TONE_MAX: f32 = 1.5;

/// Renders `world` through `camera` into an image of `size` (row-major RGB, 8 bits).
pub fn render(world: &World, bank: &TextureBank, camera: &Camera, size: ImageSize, opts: &RenderOptions) -> RgbImage {
    let (w, h) = (size.width as usize, size.height as usize);
    let cam = RayCamera::new(camera);
    let visible = visible_surfaces(world, &cam);
    let ss = opts.supersample.max(1) as usize;
    let pixel_angle = 1.0 / (ss as f32 * cam.fx.min(cam.fy));
    let offsets: Vec<f32> = (0..ss).map(|i| (i as f32 + 0.5) / ss as f32 - 0.5).collect();
    let weight = 1.0 / (ss * ss) as f32;
    let tone: Vec<[f32; TONE_STEPS]> = (0..3)
        .map(|c| {
            let mut lut = [0.0f32; TONE_STEPS];
            for (i, v) in lut.iter_mut().enumerate() {
                let x = (i as f32 + 0.5) / TONE_STEPS as f32 * TONE_MAX * opts.gain[c];
                *v = 255.0 * x.clamp(0.0, 1.0).powf(1.0 / opts.gamma.max(0.1));
            }
            lut
        })
        .collect();
    let mut buf = vec![0u8; w * h * 3];
    buf.par_chunks_mut((w * 3).max(1)).enumerate().for_each(|(y, row)| {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for dy in &offsets {
                for dx in &offsets {
                    let ray = cam.ray(x as f32 + dx, y as f32 + dy);
                    let c = shade(world, bank, &ray, &visible, pixel_angle);
                    acc[0] += c[0];
                    acc[1] += c[1];
                    acc[2] += c[2];
                }
            }
            let pixel = (y * w + x) as u64;
            for c in 0..3 {
                let idx = ((acc[c] * weight / TONE_MAX * TONE_STEPS as f32) as usize).min(TONE_STEPS - 1);
                let mut value = tone[c][idx];
                if opts.noise_sigma > 0.0 {
                    // Sum of two uniforms: a cheap bell-shaped noise of the given sigma.
                    let r = hash64(opts.noise_seed ^ (pixel * 3 + c as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
                    let a = (r & 0xFFFF) as f32 / 65536.0;
                    let b = ((r >> 16) & 0xFFFF) as f32 / 65536.0;
                    value += (a + b - 1.0) * opts.noise_sigma * 2.449_49;
                }
                row[3 * x + c] = value.round().clamp(0.0, 255.0) as u8;
            }
        }
    });
    RgbImage::from_raw(size.width, size.height, buf).unwrap_or_else(|| RgbImage::new(size.width, size.height))
}

/// The depth (camera z) of the nearest surface at every pixel centre, row-major; infinite
/// where the ray hits nothing.
pub fn render_depth(world: &World, camera: &Camera, size: ImageSize) -> Vec<f32> {
    let (w, h) = (size.width as usize, size.height as usize);
    let cam = RayCamera::new(camera);
    let visible = visible_surfaces(world, &cam);
    let mut depth = vec![f32::INFINITY; w * h];
    depth.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
        for (x, d) in row.iter_mut().enumerate() {
            let ray = cam.ray(x as f32, y as f32);
            if let Some((_, hit)) = world.trace_subset(&ray, 1e-4, f32::INFINITY, visible.iter().copied()) {
                *d = hit.s;
            }
        }
    });
    depth
}
