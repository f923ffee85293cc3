//! Textures: procedural (fractal noise, stripes, checkers, patches) and photographs, each
//! stored as a 256x256 mip-mapped RGB albedo map and sampled trilinearly, so that texture
//! detail finer than a pixel is filtered instead of aliased.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::SynthError;
use crate::rng::{Rng, hash64};

/// Side length of every texture's base level.
pub const TEXTURE_SIZE: usize = 256;

/// One mip level: `size x size` texels, row-major RGB albedo in 1/255 steps (the fourth
/// byte is padding, for aligned 4-byte loads).
#[derive(Debug, Clone)]
struct Level {
    size: usize,
    texels: Vec<[u8; 4]>,
}

/// `x.floor() as i32` without the libm call that `floor` is on baseline x86-64.
#[inline(always)]
pub(crate) fn fast_floor(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

fn quantise(c: [f32; 3]) -> [u8; 4] {
    let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(c[0]), q(c[1]), q(c[2]), 0]
}

/// A mip-mapped square texture, repeated in both directions.
#[derive(Debug, Clone)]
pub struct Texture {
    levels: Vec<Level>,
}

/// What kind of pattern a texture holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TextureKind {
    /// Fractal value noise through a colour palette.
    Noise,
    /// Sinusoidal or hard-edged stripes.
    Stripes,
    /// Checkerboard.
    Checkers,
    /// Voronoi patches of random colours.
    Patches,
    /// A photograph.
    Photo,
}

impl Texture {
    /// A texture from a base level of `TEXTURE_SIZE^2` texels.
    fn from_base(texels: Vec<[f32; 3]>) -> Self {
        // Averaging happens in floating point; each level is quantised on its own.
        let mut float_levels = vec![(TEXTURE_SIZE, texels)];
        while let Some((prev_size, prev)) = float_levels.last() {
            if *prev_size <= 1 {
                break;
            }
            let size = prev_size / 2;
            let mut texels = vec![[0.0f32; 3]; size * size];
            for y in 0..size {
                for x in 0..size {
                    let mut acc = [0.0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let t = prev[(2 * y + dy) * prev_size + 2 * x + dx];
                        for c in 0..3 {
                            acc[c] += 0.25 * t[c];
                        }
                    }
                    texels[y * size + x] = acc;
                }
            }
            float_levels.push((size, texels));
        }
        let levels = float_levels
            .into_iter()
            .map(|(size, texels)| Level {
                size,
                texels: texels.into_iter().map(quantise).collect(),
            })
            .collect();
        Self { levels }
    }

    /// Bilinear lookup in one level; `(u, v)` in base-level texels, wrapping.
    #[inline]
    fn bilinear(level: &Level, u: f32, v: f32, scale: f32) -> [f32; 3] {
        let n = level.size;
        let x = u * scale - 0.5;
        let y = v * scale - 0.5;
        let xi = fast_floor(x);
        let yi = fast_floor(y);
        let fx = x - xi as f32;
        let fy = y - yi as f32;
        let mask = n - 1; // sizes are powers of two; two's complement makes this a modulo
        let x0 = (xi as usize) & mask;
        let y0 = (yi as usize) & mask;
        let x1 = (x0 + 1) & mask;
        let y1 = (y0 + 1) & mask;
        let t = &level.texels;
        let a = t[y0 * n + x0];
        let b = t[y0 * n + x1];
        let c = t[y1 * n + x0];
        let d = t[y1 * n + x1];
        let (wa, wb, wc, wd) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        let mut out = [0.0f32; 3];
        for i in 0..3 {
            out[i] = (wa * f32::from(a[i])
                + wb * f32::from(b[i])
                + wc * f32::from(c[i])
                + wd * f32::from(d[i]))
                * (1.0 / 255.0);
        }
        out
    }

    /// Trilinear lookup at `(u, v)` (base-level texels) for a footprint of `footprint`
    /// base texels per sample.
    #[inline]
    pub fn sample(&self, u: f32, v: f32, footprint: f32) -> [f32; 3] {
        let max_level = (self.levels.len() - 1) as f32;
        let lod = footprint.max(1e-6).log2().clamp(0.0, max_level);
        let l0 = lod as usize; // lod >= 0: truncation is floor
        let f = lod - l0 as f32;
        let s0 = 1.0 / (1u32 << l0) as f32;
        let a = Self::bilinear(&self.levels[l0], u, v, s0);
        if f < 1e-3 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = Self::bilinear(&self.levels[l0 + 1], u, v, s0 * 0.5);
        [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f]
    }

    /// The mean albedo (the top mip level).
    pub fn mean(&self) -> [f32; 3] {
        self.levels
            .last()
            .map_or([0.5; 3], |l| [0, 1, 2].map(|c| f32::from(l.texels[0][c]) / 255.0))
    }
}

/// A random saturated-or-not colour.
fn random_colour(rng: &mut Rng) -> [f32; 3] {
    let grey = rng.range(0.1, 0.95) as f32;
    let sat = rng.range(0.0, 0.8) as f32;
    let mut c = [0.0f32; 3];
    for v in &mut c {
        *v = (grey + sat * (rng.f64() as f32 - 0.5)).clamp(0.02, 1.0);
    }
    c
}

/// A palette of 2-4 colours, indexed by a value in [0, 1].
fn palette_lookup(palette: &[[f32; 3]], t: f32) -> [f32; 3] {
    let n = palette.len();
    if n == 1 {
        return palette[0];
    }
    let x = t.clamp(0.0, 1.0) * (n - 1) as f32;
    let i = (x.floor() as usize).min(n - 2);
    let f = x - i as f32;
    let a = palette[i];
    let b = palette[i + 1];
    [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f]
}

/// Tileable value noise with `period` lattice cells across the texture, in [0, 1].
fn value_noise(seed: u64, period: usize, x: f32, y: f32) -> f32 {
    let px = x * period as f32 / TEXTURE_SIZE as f32;
    let py = y * period as f32 / TEXTURE_SIZE as f32;
    let ix = px.floor();
    let iy = py.floor();
    let fx = px - ix;
    let fy = py - iy;
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let lattice = |i: i64, j: i64| -> f32 {
        let i = i.rem_euclid(period as i64) as u64;
        let j = j.rem_euclid(period as i64) as u64;
        (hash64(seed ^ (i << 32) ^ j.wrapping_mul(0x9E37_79B9)) >> 40) as f32 / (1u64 << 24) as f32
    };
    let (i, j) = (ix as i64, iy as i64);
    let a = lattice(i, j);
    let b = lattice(i + 1, j);
    let c = lattice(i, j + 1);
    let d = lattice(i + 1, j + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal (fBm) tileable noise in about [0, 1].
fn fractal_noise(
    seed: u64,
    base_period: usize,
    octaves: usize,
    persistence: f32,
    x: f32,
    y: f32,
) -> f32 {
    let mut amp = 1.0;
    let mut total = 0.0;
    let mut norm = 0.0;
    let mut period = base_period;
    for o in 0..octaves {
        total += amp * value_noise(seed.wrapping_add(o as u64 * 7919), period, x, y);
        norm += amp;
        amp *= persistence;
        period = (period * 2).min(TEXTURE_SIZE);
    }
    total / norm
}

/// Builds one procedural texture.
fn procedural(kind: TextureKind, rng: &mut Rng) -> Texture {
    let n = TEXTURE_SIZE;
    let seed = rng.next_u64();
    let palette: Vec<[f32; 3]> = (0..2 + rng.below(3)).map(|_| random_colour(rng)).collect();
    let detail = rng.range(0.15, 0.45) as f32;
    let mut texels = vec![[0.0f32; 3]; n * n];
    match kind {
        TextureKind::Noise | TextureKind::Photo => {
            let base = *rng.pick(&[2usize, 4, 8, 16]).unwrap_or(&4);
            let octaves = 4 + rng.below(4);
            let persistence = rng.range(0.55, 0.8) as f32;
            let contrast = rng.range(1.0, 3.0) as f32;
            for (i, t) in texels.iter_mut().enumerate() {
                let (x, y) = ((i % n) as f32, (i / n) as f32);
                let v = fractal_noise(seed, base, octaves, persistence, x, y);
                *t = palette_lookup(&palette, 0.5 + (v - 0.5) * contrast);
            }
        }
        TextureKind::Stripes => {
            let kx = rng.below(9) as f32;
            let ky = (1 + rng.below(12)) as f32;
            let hard = rng.chance(0.5);
            let phase = rng.range(0.0, std::f64::consts::TAU) as f32;
            for (i, t) in texels.iter_mut().enumerate() {
                let (x, y) = ((i % n) as f32, (i / n) as f32);
                let arg = std::f32::consts::TAU * (kx * x + ky * y) / n as f32 + phase;
                let wobble = fractal_noise(seed, 4, 3, 0.5, x, y) - 0.5;
                let mut v = 0.5 + 0.5 * (arg + 2.0 * wobble).sin();
                if hard {
                    v = if v > 0.5 { 1.0 } else { 0.0 };
                }
                let d = fractal_noise(seed ^ 1, 16, 3, 0.6, x, y);
                let c = palette_lookup(&palette, v);
                *t = c.map(|ch| ch * (1.0 - detail + 2.0 * detail * d));
            }
        }
        TextureKind::Checkers => {
            let cells = *rng.pick(&[4usize, 8, 16]).unwrap_or(&8);
            let cell = n / cells;
            for (i, t) in texels.iter_mut().enumerate() {
                let (xi, yi) = (i % n, i / n);
                let parity = ((xi / cell) + (yi / cell)) % 2;
                let d = fractal_noise(seed, 16, 4, 0.6, xi as f32, yi as f32);
                let c = if parity == 0 { palette[0] } else { palette[1] };
                *t = c.map(|ch| ch * (1.0 - detail + 2.0 * detail * d));
            }
        }
        TextureKind::Patches => {
            let count = 8 + rng.below(40);
            let sites: Vec<([f32; 2], [f32; 3])> = (0..count)
                .map(|_| {
                    (
                        [rng.range(0.0, n as f64) as f32, rng.range(0.0, n as f64) as f32],
                        random_colour(rng),
                    )
                })
                .collect();
            let nf = n as f32;
            for (i, t) in texels.iter_mut().enumerate() {
                let (x, y) = ((i % n) as f32, (i / n) as f32);
                let mut best = f32::MAX;
                let mut colour = [0.5f32; 3];
                for (p, c) in &sites {
                    let mut dx = (x - p[0]).abs();
                    let mut dy = (y - p[1]).abs();
                    dx = dx.min(nf - dx);
                    dy = dy.min(nf - dy);
                    let d2 = dx * dx + dy * dy;
                    if d2 < best {
                        best = d2;
                        colour = *c;
                    }
                }
                let d = fractal_noise(seed, 8, 4, 0.6, x, y);
                *t = colour.map(|ch| ch * (1.0 - detail + 2.0 * detail * d));
            }
        }
    }
    Texture::from_base(texels)
}

/// A photograph: centre square crop, resized to the texture size, treated as albedo.
fn photo(path: &Path) -> Result<Texture, SynthError> {
    // The preprocessing loader: bounded reading, size limits, truncation is an error.
    let rgb = crate::preprocess::load_rgb(path)
        .map_err(|e| SynthError::Texture { path: path.to_path_buf(), message: e.to_string() })?;
    let (w, h) = rgb.dimensions();
    let side = w.min(h);
    if side < 16 {
        return Err(SynthError::Texture {
            path: path.to_path_buf(),
            message: format!("image is {w}x{h}, too small to use as a texture (needs 16x16)"),
        });
    }
    let crop =
        image::imageops::crop_imm(&rgb, (w - side) / 2, (h - side) / 2, side, side).to_image();
    let n = TEXTURE_SIZE as u32;
    let small = image::imageops::resize(&crop, n, n, image::imageops::FilterType::Triangle);
    let texels = small.pixels().map(|p| p.0.map(|c| f32::from(c) / 255.0)).collect();
    Ok(Texture::from_base(texels))
}

/// The image files of a folder (png, jpg, jpeg, bmp, tif), sorted by name.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>, SynthError> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| SynthError::TextureDir { path: dir.to_path_buf(), message: e.to_string() })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                })
        })
        .collect();
    files.sort();
    Ok(files)
}

/// All textures a sampler draws from.
#[derive(Debug, Clone)]
pub struct TextureBank {
    /// The textures.
    pub textures: Vec<Texture>,
    /// The kind of each texture.
    pub kinds: Vec<TextureKind>,
}

impl TextureBank {
    /// `procedural` procedural textures (an equal share of each kind) from `seed`, plus
    /// the photographs in `photo_dir` (files that cannot be decoded are an error; a folder
    /// without any image is an error).
    pub fn new(
        seed: u64,
        procedural_count: usize,
        photo_dir: Option<&Path>,
    ) -> Result<Self, SynthError> {
        // Periodic patterns (stripes, checkers) are ambiguous to match: 2 of 7.
        let kinds = [
            TextureKind::Noise,
            TextureKind::Patches,
            TextureKind::Stripes,
            TextureKind::Noise,
            TextureKind::Checkers,
            TextureKind::Patches,
            TextureKind::Noise,
        ];
        let mut out: Vec<(TextureKind, Texture)> = (0..procedural_count)
            .into_par_iter()
            .map(|i| {
                let kind = kinds[i % kinds.len()];
                let mut rng = Rng::new(seed, 0x7E57 + i as u64);
                (kind, procedural(kind, &mut rng))
            })
            .collect();
        if let Some(dir) = photo_dir {
            let files = image_files(dir)?;
            if files.is_empty() {
                return Err(SynthError::TextureDir {
                    path: dir.to_path_buf(),
                    message: "holds no .png/.jpg image".into(),
                });
            }
            let photos = files
                .par_iter()
                .map(|f| photo(f).map(|t| (TextureKind::Photo, t)))
                .collect::<Result<Vec<_>, _>>()?;
            out.extend(photos);
        }
        let (kinds, textures) = out.into_iter().unzip();
        Ok(Self { textures, kinds })
    }

    /// Indices of the photographs.
    pub fn photos(&self) -> Vec<usize> {
        self.kinds
            .iter()
            .enumerate()
            .filter(|(_, k)| **k == TextureKind::Photo)
            .map(|(i, _)| i)
            .collect()
    }

    /// Indices of the procedural textures.
    pub fn procedural(&self) -> Vec<usize> {
        self.kinds
            .iter()
            .enumerate()
            .filter(|(_, k)| **k != TextureKind::Photo)
            .map(|(i, _)| i)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mip_levels_average_and_lookups_are_in_range() {
        let bank = TextureBank::new(3, 5, None).unwrap();
        assert_eq!(bank.textures.len(), 5);
        for t in &bank.textures {
            assert_eq!(t.levels.len(), 9);
            let base = &t.levels[0].texels;
            let mean: f32 =
                base.iter().map(|c| f32::from(c[0]) / 255.0).sum::<f32>() / base.len() as f32;
            assert!((mean - t.mean()[0]).abs() < 2.0 / 255.0);
            for (u, v, f) in [(0.0, 0.0, 1.0), (-17.3, 900.2, 3.0), (12.5, 7.5, 1000.0)] {
                let c = t.sample(u, v, f);
                assert!(c.iter().all(|x| (0.0..=1.0).contains(x)), "{c:?}");
            }
            // A huge footprint gives the mean colour.
            let far = t.sample(10.0, 10.0, 1e6);
            assert!((far[1] - t.mean()[1]).abs() < 1e-5);
        }
    }

    #[test]
    fn procedural_textures_have_contrast() {
        let bank = TextureBank::new(11, 8, None).unwrap();
        for t in &bank.textures {
            let base = &t.levels[0].texels;
            let lum: Vec<f32> =
                base.iter().map(|c| f32::from(c[0]) + f32::from(c[1]) + f32::from(c[2])).collect();
            let mean = lum.iter().sum::<f32>() / lum.len() as f32;
            let var = lum.iter().map(|l| (l - mean).powi(2)).sum::<f32>() / lum.len() as f32;
            assert!(var > 1e-3 * 255.0 * 255.0, "variance {var}"); // 1e-3 in [0, 1] units
        }
    }

    #[test]
    fn bad_texture_folders_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let msg = TextureBank::new(0, 1, Some(dir.path())).unwrap_err().to_string();
        assert!(msg.contains("no .png/.jpg"), "{msg}");
        std::fs::write(dir.path().join("broken.png"), b"not a png").unwrap();
        let msg = TextureBank::new(0, 1, Some(dir.path())).unwrap_err().to_string();
        assert!(msg.contains("broken.png"), "{msg}");
        assert!(TextureBank::new(0, 1, Some(&dir.path().join("missing"))).is_err());
    }
}
