//! A world to render: surfaces (shape + material), one directional light and an ambient
//! term, and the background colour seen where a ray hits nothing.

use nalgebra::Vector3;

use super::shape::{Frame, Hit, Ray, Shape, V3};
use super::texture::{TEXTURE_SIZE, TextureBank};
use crate::rng::Rng;

/// How a surface looks.
#[derive(Debug, Clone, Copy)]
pub struct Material {
    /// Index of the texture in the bank, or `None` for a textureless surface.
    pub texture: Option<usize>,
    /// Texture texels per world unit.
    pub texels_per_unit: f32,
    /// Rotation of the texture on the surface (cos, sin).
    pub rotation: [f32; 2],
    /// Offset of the texture in texels.
    pub offset: [f32; 2],
    /// Colour multiplier (the albedo itself for textureless surfaces).
    pub tint: [f32; 3],
}

impl Material {
    /// A textureless surface of one albedo.
    pub fn flat(albedo: [f32; 3]) -> Self {
        Self {
            texture: None,
            texels_per_unit: 1.0,
            rotation: [1.0, 0.0],
            offset: [0.0, 0.0],
            tint: albedo,
        }
    }
}

/// A shape with a material.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    /// Geometry.
    pub shape: Shape,
    /// Appearance.
    pub material: Material,
}

/// Everything the renderer needs besides the camera.
#[derive(Debug, Clone)]
pub struct World {
    /// The surfaces.
    pub surfaces: Vec<Surface>,
    /// Unit direction towards the light.
    pub light_dir: V3,
    /// Intensity of the directional light.
    pub light: f32,
    /// Ambient intensity.
    pub ambient: f32,
    /// Colour where rays hit nothing.
    pub background: [f32; 3],
    /// The world's up direction.
    pub up: Vector3<f64>,
    /// Metres per world unit (1 for free scenes, 0.001 for the millimetre object scenes).
    pub metres_per_unit: f64,
    /// Specular highlights of the surfaces, or `None`: every surface matte (Lambertian).
    pub gloss: Option<Gloss>,
}

/// Specular reflection (Blinn-Phong) of a world's surfaces, drawn per surface from a seed,
/// so both views of a scene see the same materials and only the highlights move with the view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gloss {
    /// Seed of the per-surface draws.
    pub seed: u64,
}

impl Gloss {
    /// Share of surfaces without a highlight.
    pub const MATTE_SHARE: f32 = 0.4;

    /// Strength (of the directional light) and Blinn-Phong exponent of surface `index`'s
    /// highlight: `MATTE_SHARE` of the surfaces have none (strength 0), the others 0.05-0.6
    /// with an exponent of 8-256 (log-uniform: broad sheen to a sharp glint).
    pub fn of(&self, index: usize) -> (f32, f32) {
        let h = crate::rng::hash64(self.seed ^ (index as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
        let unit = |k: u32| ((h >> (k * 21)) & 0x1F_FFFF) as f32 / (1u32 << 21) as f32;
        if unit(0) < Self::MATTE_SHARE {
            return (0.0, 1.0);
        }
        (0.05 + 0.55 * unit(1), 8.0 * 32f32.powf(unit(2)))
    }
}

impl World {
    /// The nearest surface hit by a ray beyond `s_min`: its index and the hit.
    #[inline]
    pub fn trace(&self, ray: &Ray, s_min: f32) -> Option<(usize, Hit)> {
        self.trace_subset(ray, s_min, f32::INFINITY, 0..self.surfaces.len())
    }

    /// [`World::trace`] over the surfaces with the given indices, up to `s_max`.
    #[inline]
    pub fn trace_subset(
        &self,
        ray: &Ray,
        s_min: f32,
        s_max: f32,
        indices: impl IntoIterator<Item = usize>,
    ) -> Option<(usize, Hit)> {
        let mut best: Option<(usize, Hit)> = None;
        let mut s_best = s_max;
        for i in indices {
            if let Some(h) = self.surfaces[i].shape.intersect(ray, s_min, s_best) {
                s_best = h.s;
                best = Some((i, h));
            }
        }
        best
    }
}

/// Converts a world vector to the renderer's precision.
pub fn v3(v: &Vector3<f64>) -> V3 {
    V3::new(v.x as f32, v.y as f32, v.z as f32)
}

/// What a scene's appearance draws from.
#[derive(Debug, Clone, Copy)]
pub struct Appearance<'a> {
    /// The texture bank.
    pub bank: &'a TextureBank,
    /// Whether surfaces carry textures (false: every surface one albedo).
    pub textured: bool,
    /// The share of textured surfaces that use a photograph, when the bank has any.
    pub photo_share: f64,
    /// For textureless scenes: one albedo for all surfaces.
    pub single_albedo: Option<[f32; 3]>,
}

fn random_albedo(rng: &mut Rng) -> [f32; 3] {
    let grey = rng.range(0.25, 0.9) as f32;
    let tint = rng.range(0.0, 0.25) as f32;
    [0, 1, 2].map(|_| (grey + tint * (rng.f64() as f32 - 0.5)).clamp(0.05, 1.0))
}

/// A random material for a surface about `extent` world units across.
pub fn random_material(rng: &mut Rng, look: &Appearance<'_>, extent: f64) -> Material {
    if !look.textured || rng.chance(0.05) {
        return Material::flat(look.single_albedo.unwrap_or_else(|| random_albedo(rng)));
    }
    let photos = look.bank.photos();
    let procedural = look.bank.procedural();
    let texture = if !photos.is_empty() && (procedural.is_empty() || rng.chance(look.photo_share)) {
        photos[rng.below(photos.len())]
    } else {
        procedural[rng.below(procedural.len())]
    };
    // One texture tile spans 0.2-1 of the surface.
    let tile = extent * rng.log_range(0.2, 1.0);
    let angle = rng.range(0.0, std::f64::consts::TAU);
    let gain = rng.range(0.75, 1.1) as f32;
    Material {
        texture: Some(texture),
        texels_per_unit: (TEXTURE_SIZE as f64 / tile.max(1e-9)) as f32,
        rotation: [angle.cos() as f32, angle.sin() as f32],
        offset: [rng.range(0.0, 256.0) as f32, rng.range(0.0, 256.0) as f32],
        tint: [0, 1, 2].map(|_| gain * rng.range(0.85, 1.1) as f32),
    }
}

/// A frame whose `z` is `normal` and whose `x` is as horizontal as possible given `up`.
fn wall_frame(normal: &Vector3<f64>, up: &Vector3<f64>) -> Frame {
    let z = normal.normalize();
    let mut x = up.cross(&z);
    if x.norm() < 1e-6 {
        x = z.cross(&Vector3::x());
        if x.norm() < 1e-6 {
            x = z.cross(&Vector3::y());
        }
    }
    let x = x.normalize();
    let y = z.cross(&x);
    Frame { x: v3(&x), y: v3(&y), z: v3(&z) }
}

/// A frame with `z` along `axis`, turned by `angle` about it.
fn axis_frame(axis: &Vector3<f64>, angle: f64) -> Frame {
    Frame::from_z(v3(axis), angle as f32)
}

/// A random light from above, from the side the cameras are on.
fn random_light(rng: &mut Rng, up: &Vector3<f64>, towards_viewer: &Vector3<f64>) -> (V3, f32, f32) {
    let side = rng.unit_vector();
    let dir =
        (up * rng.range(0.4, 1.2) + towards_viewer * rng.range(0.0, 0.8) + side * 0.6).normalize();
    (v3(&dir), rng.range(0.5, 0.95) as f32, rng.range(0.2, 0.5) as f32)
}

/// Adds `count` random objects resting on the plane through `base` with normal `up`,
/// within `radius` of `base`; object sizes scale with `size`.
#[allow(clippy::too_many_arguments)] // a private helper; its call sites name every value
fn add_objects(
    rng: &mut Rng,
    look: &Appearance<'_>,
    surfaces: &mut Vec<Surface>,
    base: &Vector3<f64>,
    up: &Vector3<f64>,
    radius: f64,
    size: (f64, f64),
    count: usize,
) {
    let frame = wall_frame(up, &Vector3::new(0.3, 0.5, 0.8));
    let (ex, ey) = (frame.x.cast::<f64>(), frame.y.cast::<f64>());
    for _ in 0..count {
        let r = rng.range(0.0, 1.0).sqrt() * radius;
        let a = rng.range(0.0, std::f64::consts::TAU);
        let foot = base + ex * (r * a.cos()) + ey * (r * a.sin());
        let s = rng.range(size.0, size.1);
        let spin = rng.range(0.0, std::f64::consts::TAU);
        let shape = match rng.below(4) {
            0 => {
                let half =
                    [s * rng.range(0.3, 0.6), s * rng.range(0.3, 0.6), s * rng.range(0.2, 0.9)];
                Shape::Cuboid {
                    center: v3(&(foot + up * half[2])),
                    frame: axis_frame(up, spin),
                    half: half.map(|h| h as f32),
                }
            }
            1 => {
                let radius = s * rng.range(0.25, 0.5);
                Shape::Sphere {
                    center: v3(&(foot + up * radius)),
                    radius: radius as f32,
                    frame: axis_frame(&rng.unit_vector(), spin),
                }
            }
            2 => {
                let radius = s * rng.range(0.15, 0.4);
                let half_height = s * rng.range(0.2, 0.8);
                Shape::Cylinder {
                    center: v3(&(foot + up * half_height)),
                    frame: axis_frame(up, spin),
                    radius: radius as f32,
                    half_height: half_height as f32,
                }
            }
            _ => {
                // A cylinder lying on its side.
                let radius = s * rng.range(0.12, 0.3);
                let half_height = s * rng.range(0.3, 0.7);
                let axis = ex * spin.cos() + ey * spin.sin();
                Shape::Cylinder {
                    center: v3(&(foot + up * radius)),
                    frame: axis_frame(&axis, 0.0),
                    radius: radius as f32,
                    half_height: half_height as f32,
                }
            }
        };
        let (_, extent) = shape.bounding_sphere();
        let material = random_material(rng, look, 2.0 * f64::from(extent));
        surfaces.push(Surface { shape, material });
    }
}

/// An object group on a table, with a wall behind it when `walls` (the DTU-like scene;
/// rigs that circle the object all round go without).
///
/// `target` is the centre of the group, `up` the table normal, `towards_cameras` a unit
/// vector from the group to the cameras and `radius` the radius of the group, all in world
/// units. The wall stands on the far side of the group from the cameras.
#[allow(clippy::too_many_arguments)] // plain numbers of one scene layout, all named at the call
pub fn object_world(
    rng: &mut Rng,
    look: &Appearance<'_>,
    target: &Vector3<f64>,
    up: &Vector3<f64>,
    towards_cameras: &Vector3<f64>,
    radius: f64,
    walls: bool,
    metres_per_unit: f64,
) -> World {
    let up = up.normalize();
    let mut surfaces = Vec::new();
    let table_drop = radius * rng.range(0.3, 0.7);
    let table_centre = target - up * table_drop;
    let table_frame = wall_frame(&up, &towards_cameras.cross(&up));
    surfaces.push(Surface {
        shape: Shape::Quad {
            center: v3(&table_centre),
            frame: table_frame,
            half: [(12.0 * radius) as f32, (12.0 * radius) as f32],
        },
        material: random_material(rng, look, radius * 4.0),
    });
    // Back wall behind the group, facing the cameras, and sometimes side walls.
    let mut back = towards_cameras - up * towards_cameras.dot(&up);
    if back.norm() < 1e-6 {
        back = up.cross(&Vector3::x());
    }
    let back = back.normalize();
    if walls {
        let wall_distance = radius * rng.range(1.8, 5.0);
        let wall_height = radius * 12.0;
        let wall_centre = table_centre - back * wall_distance + up * (wall_height * 0.5);
        surfaces.push(Surface {
            shape: Shape::Quad {
                center: v3(&wall_centre),
                frame: wall_frame(&back, &up),
                half: [(12.0 * radius) as f32, (wall_height * 0.5) as f32],
            },
            material: random_material(rng, look, radius * 5.0),
        });
    }
    let count = 3 + rng.below(6);
    add_objects(
        rng,
        look,
        &mut surfaces,
        &table_centre,
        &up,
        radius * 0.85,
        (radius * 0.35, radius * 0.9),
        count,
    );
    let (light_dir, light, ambient) = random_light(rng, &up, towards_cameras);
    let grey = rng.range(0.02, 0.3) as f32;
    World {
        surfaces,
        light_dir,
        light,
        ambient,
        background: [grey; 3],
        up,
        metres_per_unit,
        gloss: None,
    }
}

/// The region free-motion cameras may move in.
#[derive(Debug, Clone, Copy)]
pub struct FreeSpace {
    /// Lower corner of the box cameras stay in.
    pub min: Vector3<f64>,
    /// Upper corner.
    pub max: Vector3<f64>,
}

/// A room (box interior with furniture) or a street (ground with buildings), in metres with
/// `z` up; returns the world and the space cameras may occupy.
pub fn free_world(rng: &mut Rng, look: &Appearance<'_>) -> (World, FreeSpace) {
    let up: Vector3<f64> = Vector3::z();
    let mut surfaces = Vec::new();
    let space;
    let background;
    if rng.chance(0.6) {
        let (sx, sy, sz) = (rng.range(4.0, 10.0), rng.range(4.0, 10.0), rng.range(2.5, 4.0));
        let faces: [(Vector3<f64>, Vector3<f64>, [f64; 2]); 6] = [
            (
                Vector3::new(0.0, 0.0, 1.0),
                Vector3::new(sx / 2.0, sy / 2.0, 0.0),
                [sx / 2.0, sy / 2.0],
            ),
            (
                Vector3::new(0.0, 0.0, -1.0),
                Vector3::new(sx / 2.0, sy / 2.0, sz),
                [sx / 2.0, sy / 2.0],
            ),
            (
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(0.0, sy / 2.0, sz / 2.0),
                [sy / 2.0, sz / 2.0],
            ),
            (
                Vector3::new(-1.0, 0.0, 0.0),
                Vector3::new(sx, sy / 2.0, sz / 2.0),
                [sy / 2.0, sz / 2.0],
            ),
            (
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(sx / 2.0, 0.0, sz / 2.0),
                [sx / 2.0, sz / 2.0],
            ),
            (
                Vector3::new(0.0, -1.0, 0.0),
                Vector3::new(sx / 2.0, sy, sz / 2.0),
                [sx / 2.0, sz / 2.0],
            ),
        ];
        for (normal, centre, half) in faces {
            let along = if normal.z.abs() > 0.5 { Vector3::y() } else { up };
            let frame = wall_frame(&normal, &along);
            surfaces.push(Surface {
                shape: Shape::Quad {
                    center: v3(&centre),
                    frame,
                    half: [half[0] as f32 + 1e-3, half[1] as f32 + 1e-3],
                },
                material: random_material(rng, look, 1.5),
            });
        }
        let count = 3 + rng.below(8);
        add_objects(
            rng,
            look,
            &mut surfaces,
            &Vector3::new(sx / 2.0, sy / 2.0, 0.0),
            &up,
            0.45 * sx.min(sy),
            (0.3, 1.1),
            count,
        );
        space = FreeSpace {
            min: Vector3::new(0.4, 0.4, 0.6),
            max: Vector3::new(sx - 0.4, sy - 0.4, (sz - 0.4).min(2.2)),
        };
        background = [0.0; 3];
    } else {
        let road = rng.range(6.0, 14.0);
        let length = 80.0;
        surfaces.push(Surface {
            shape: Shape::Quad {
                center: V3::zeros(),
                frame: wall_frame(&up, &Vector3::y()),
                half: [60.0, length as f32],
            },
            material: random_material(rng, look, 2.0),
        });
        for sign in [-1.0, 1.0] {
            let mut y = -length / 2.0;
            while y < length / 2.0 {
                let width = rng.range(5.0, 15.0);
                let depth = rng.range(5.0, 12.0);
                let height = rng.range(3.0, 20.0);
                let setback = rng.range(0.0, 3.0);
                let centre = Vector3::new(
                    sign * (road / 2.0 + setback + depth / 2.0),
                    y + width / 2.0,
                    height / 2.0,
                );
                surfaces.push(Surface {
                    shape: Shape::Cuboid {
                        center: v3(&centre),
                        frame: Frame { x: V3::x(), y: V3::y(), z: V3::z() },
                        half: [(depth / 2.0) as f32, (width / 2.0) as f32, (height / 2.0) as f32],
                    },
                    material: random_material(rng, look, 3.0),
                });
                y += width + rng.range(0.0, 3.0);
            }
        }
        let count = 4 + rng.below(10);
        for _ in 0..count {
            let mut objects = Vec::new();
            let foot =
                Vector3::new(rng.range(-road / 2.0, road / 2.0), rng.range(-30.0, 30.0), 0.0);
            add_objects(rng, look, &mut objects, &foot, &up, 0.5, (0.4, 2.0), 1);
            surfaces.extend(objects);
        }
        space = FreeSpace {
            min: Vector3::new(-road / 2.0 + 0.8, -25.0, 1.0),
            max: Vector3::new(road / 2.0 - 0.8, 25.0, 2.5),
        };
        let sky = rng.range(0.5, 0.95) as f32;
        background = [sky * 0.85, sky * 0.92, sky];
    }
    let towards = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0);
    let (light_dir, light, mut ambient) = random_light(rng, &up, &towards);
    // Rooms and streets have walls facing away from any one light: more ambient light.
    ambient += rng.range(0.1, 0.25) as f32;
    let world = World {
        surfaces,
        light_dir,
        light,
        ambient,
        background,
        up,
        metres_per_unit: 1.0,
        gloss: None,
    };
    (world, space)
}
