//! Ray casting with supersampling: one ray per sub-pixel through the camera's exact
//! intrinsics, nearest hit over all surfaces, Lambertian shading, box-filtered to the
//! pixel, then exposure, gamma and optional sensor noise.

use image::RgbImage;
use rayon::prelude::*;

use super::shape::{Hit, Ray, Shape, V3};
use super::texture::{TEXTURE_SIZE, TextureBank, fast_floor};
use super::world::World;
use crate::camera::{Camera, ImageSize};
use crate::rng::hash64;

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

/// Side of the square screen tiles that surfaces are binned into.
const TILE: usize = 16;

/// Which surfaces may be seen in each screen tile: the surfaces whose conservative screen
/// bounding box (projected hull corners, the whole image when a corner is behind the
/// camera) overlaps the tile.
struct Tiles {
    columns: usize,
    lists: Vec<Vec<u32>>,
}

impl Tiles {
    fn new(world: &World, cam: &RayCamera, w: usize, h: usize) -> Self {
        let columns = w.div_ceil(TILE).max(1);
        let rows = h.div_ceil(TILE).max(1);
        let mut lists = vec![Vec::new(); columns * rows];
        for (i, surface) in world.surfaces.iter().enumerate() {
            let Some((x0, y0, x1, y1)) = cam.screen_box(&surface.shape, w, h) else { continue };
            for ty in y0 / TILE..=y1 / TILE {
                for tx in x0 / TILE..=x1 / TILE {
                    lists[ty * columns + tx].push(i as u32);
                }
            }
        }
        Self { columns, lists }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> &[u32] {
        &self.lists[(y / TILE) * self.columns + x / TILE]
    }
}

impl RayCamera {
    /// Camera coordinates of a world point.
    #[inline]
    fn to_camera(&self, p: &V3) -> V3 {
        let d = p - self.origin;
        V3::new(self.axes[0].dot(&d), self.axes[1].dot(&d), self.axes[2].dot(&d))
    }

    /// The pixel box `(x0, y0, x1, y1)` (inclusive, clamped) a shape may cover, or `None`
    /// when it is wholly behind the camera or outside the image.
    fn screen_box(
        &self,
        shape: &Shape,
        w: usize,
        h: usize,
    ) -> Option<(usize, usize, usize, usize)> {
        let full = Some((0, 0, w.saturating_sub(1), h.saturating_sub(1)));
        let (c, r) = shape.bounding_sphere();
        let cc = self.to_camera(&c);
        if cc.z + r <= 0.0 {
            return None;
        }
        let corners = shape.hull_corners();
        let (mut u0, mut v0, mut u1, mut v1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in &corners {
            let q = self.to_camera(p);
            if q.z <= 1e-6 * r.max(1e-6) {
                return full;
            }
            let v = self.fy * q.y / q.z + self.cy;
            let u = self.fx * q.x / q.z + self.skew * q.y / q.z + self.cx;
            u0 = u0.min(u);
            u1 = u1.max(u);
            v0 = v0.min(v);
            v1 = v1.max(v);
        }
        // One pixel of margin covers the sub-pixel rays.
        let (u0, v0, u1, v1) = (u0 - 1.5, v0 - 1.5, u1 + 1.5, v1 + 1.5);
        if !(u0.is_finite() && u1.is_finite() && v0.is_finite() && v1.is_finite()) {
            return full;
        }
        if u1 < 0.0 || v1 < 0.0 || u0 > w as f32 || v0 > h as f32 {
            return None;
        }
        let clamp_x = |u: f32| (u.max(0.0) as usize).min(w.saturating_sub(1));
        let clamp_y = |v: f32| (v.max(0.0) as usize).min(h.saturating_sub(1));
        Some((clamp_x(u0), clamp_y(v0), clamp_x(u1), clamp_y(v1)))
    }
}

/// Identifier of what a ray hit (surface and face), `MISS` for nothing.
const MISS: u32 = u32::MAX;

#[inline]
fn trace_id(world: &World, ray: &Ray, list: &[u32]) -> Option<(usize, Hit)> {
    world.trace_subset(ray, 1e-4, f32::INFINITY, list.iter().map(|&i| i as usize))
}

/// Linear colour of a ray's hit (or the background); `pixel_angle` is the angular size
/// of the area the ray stands for, for texture filtering.
#[inline]
fn shade(
    world: &World,
    bank: &TextureBank,
    ray: &Ray,
    hit: Option<(usize, Hit)>,
    pixel_angle: f32,
) -> [f32; 3] {
    let Some((i, hit)) = hit else {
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
            let mut u = (c * hit.uv[0] - s * hit.uv[1]) * m.texels_per_unit + m.offset[0];
            let mut v = (s * hit.uv[0] + c * hit.uv[1]) * m.texels_per_unit + m.offset[1];
            // Every repeat of the texture gets its own random shift, so that no patch
            // repeats exactly across a surface (repeats would make matching ambiguous).
            let cell_u = fast_floor(u * (1.0 / TEXTURE_SIZE as f32));
            let cell_v = fast_floor(v * (1.0 / TEXTURE_SIZE as f32));
            let h = hash64(
                (u64::from(cell_u as u32) << 32) ^ u64::from(cell_v as u32) ^ ((i as u64) << 52),
            );
            u += (h & 0xFFFF) as f32 * (TEXTURE_SIZE as f32 / 65536.0);
            v += ((h >> 16) & 0xFFFF) as f32 * (TEXTURE_SIZE as f32 / 65536.0);
            let footprint = hit.s * d_len * pixel_angle / cos_view.max(0.3) * m.texels_per_unit;
            let a = bank.textures[t].sample(u, v, footprint);
            [a[0] * m.tint[0], a[1] * m.tint[1], a[2] * m.tint[2]]
        }
    };
    let lambert = n.dot(&world.light_dir).max(0.0);
    let e = world.ambient + world.light * lambert;
    let highlight = match world.gloss {
        Some(gloss) if lambert > 0.0 => {
            let (strength, exponent) = gloss.of(i);
            // Blinn-Phong: the half vector between the light and the way back to the camera
            let half = (world.light_dir - ray.d / d_len).normalize();
            if strength > 0.0 {
                world.light * strength * n.dot(&half).max(0.0).powf(exponent)
            } else {
                0.0
            }
        }
        _ => 0.0,
    };
    [albedo[0] * e + highlight, albedo[1] * e + highlight, albedo[2] * e + highlight]
}

/// Entries of the tone curve lookup table (linear value in [0, 1.5) to 8 bits).
const TONE_STEPS: usize = 2048;
const TONE_MAX: f32 = 1.5;

/// Renders `world` through `camera` into an image of `size` (row-major RGB, 8 bits).
///
/// Anti-aliasing: one ray per pixel centre shades every pixel, with textures filtered
/// (trilinear mip-mapping) over the pixel's footprint; every pixel whose centre ray hits a
/// different surface or face than one of its four neighbours (silhouettes, creases) is then
/// rendered again with `supersample x supersample` rays (box filter). With
/// `RenderOptions::supersample == 1` no pixel is supersampled.
pub fn render(
    world: &World,
    bank: &TextureBank,
    camera: &Camera,
    size: ImageSize,
    opts: &RenderOptions,
) -> RgbImage {
    let (w, h) = (size.width as usize, size.height as usize);
    let cam = RayCamera::new(camera);
    let tiles = Tiles::new(world, &cam, w, h);
    let ss = opts.supersample.max(1) as usize;
    let pixel_angle = 1.0 / cam.fx.min(cam.fy);
    let sub_angle = pixel_angle / ss as f32;
    let offsets: Vec<f32> = (0..ss).map(|i| (i as f32 + 0.5) / ss as f32 - 0.5).collect();
    let weight = 1.0 / (ss * ss) as f32;
    // Pass 1: pixel centres.
    let mut ids = vec![MISS; w * h];
    let mut colour = vec![[0.0f32; 3]; w * h];
    ids.par_chunks_mut(w.max(1)).zip(colour.par_chunks_mut(w.max(1))).enumerate().for_each(
        |(y, (id_row, c_row))| {
            for x in 0..w {
                let ray = cam.ray(x as f32, y as f32);
                let hit = trace_id(world, &ray, tiles.at(x, y));
                id_row[x] = hit.map_or(MISS, |(i, h)| ((i as u32) << 3) | u32::from(h.part));
                c_row[x] = shade(world, bank, &ray, hit, pixel_angle);
            }
        },
    );
    // Pass 2: supersample the pixels on an edge.
    if ss > 1 {
        colour.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, c_row)| {
            for x in 0..w {
                let id = ids[y * w + x];
                let edge = (x > 0 && ids[y * w + x - 1] != id)
                    || (x + 1 < w && ids[y * w + x + 1] != id)
                    || (y > 0 && ids[(y - 1) * w + x] != id)
                    || (y + 1 < h && ids[(y + 1) * w + x] != id);
                if !edge {
                    continue;
                }
                let list = tiles.at(x, y);
                let mut acc = [0.0f32; 3];
                for dy in &offsets {
                    for dx in &offsets {
                        let ray = cam.ray(x as f32 + dx, y as f32 + dy);
                        let c = shade(world, bank, &ray, trace_id(world, &ray, list), sub_angle);
                        acc[0] += c[0];
                        acc[1] += c[1];
                        acc[2] += c[2];
                    }
                }
                c_row[x] = acc.map(|a| a * weight);
            }
        });
    }
    // Tone curve and noise.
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
            let pixel = y * w + x;
            let acc = colour[pixel];
            for c in 0..3 {
                let idx = ((acc[c] / TONE_MAX * TONE_STEPS as f32) as usize).min(TONE_STEPS - 1);
                let mut value = tone[c][idx];
                if opts.noise_sigma > 0.0 {
                    // Sum of two uniforms: a cheap bell-shaped noise of the given sigma.
                    let r = hash64(
                        opts.noise_seed
                            ^ ((pixel * 3 + c) as u64).wrapping_mul(0xD1B5_4A32_D192_ED03),
                    );
                    let a = (r & 0xFFFF) as f32 / 65536.0;
                    let b = ((r >> 16) & 0xFFFF) as f32 / 65536.0;
                    value += (a + b - 1.0) * opts.noise_sigma * 2.449_49;
                }
                row[3 * x + c] = (value.clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    });
    RgbImage::from_raw(size.width, size.height, buf)
        .unwrap_or_else(|| RgbImage::new(size.width, size.height))
}

/// The depth (camera z) of the nearest surface at every pixel centre, row-major; infinite
/// where the ray hits nothing.
pub fn render_depth(world: &World, camera: &Camera, size: ImageSize) -> Vec<f32> {
    let (w, h) = (size.width as usize, size.height as usize);
    let cam = RayCamera::new(camera);
    let tiles = Tiles::new(world, &cam, w, h);
    let mut depth = vec![f32::INFINITY; w * h];
    depth.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
        for (x, d) in row.iter_mut().enumerate() {
            let ray = cam.ray(x as f32, y as f32);
            if let Some((_, hit)) = trace_id(world, &ray, tiles.at(x, y)) {
                *d = hit.s;
            }
        }
    });
    depth
}
