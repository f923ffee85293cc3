//! Ray-traceable primitives: finite planes (quads), boxes, spheres and capped cylinders.
//!
//! Rays are `o + s d` with `d` scaled so that its camera-z component is 1: the hit parameter
//! `s` is then the depth along the camera's optical axis. Every hit reports a unit normal
//! and surface coordinates `uv` in world units, so that a texture's scale is the same on
//! every face.

use nalgebra::Vector3;

/// Single-precision 3-vector used by the renderer.
pub type V3 = Vector3<f32>;

/// A ray `o + s d`.
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Origin (the camera centre).
    pub o: V3,
    /// Direction (not normalised).
    pub d: V3,
}

/// Where a ray meets a surface.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub s: f32,
    /// Unit surface normal (either side).
    pub normal: V3,
    /// Surface coordinates in world units.
    pub uv: [f32; 2],
    /// Which face of the shape was hit (box faces 0-5, cylinder side 0 and caps 1-2).
    pub part: u8,
}

/// An orthonormal frame: three unit axes as world vectors.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    /// First axis.
    pub x: V3,
    /// Second axis.
    pub y: V3,
    /// Third axis (for cylinders the axis of symmetry, for quads the normal).
    pub z: V3,
}

impl Frame {
    /// A right-handed frame whose third axis is `z` (normalised); the other two are any
    /// perpendicular pair turned by `angle` about `z`.
    pub fn from_z(z: V3, angle: f32) -> Self {
        let z = z.normalize();
        let helper = if z.x.abs() < 0.9 { V3::x() } else { V3::y() };
        let x0 = helper.cross(&z).normalize();
        let y0 = z.cross(&x0);
        let (s, c) = angle.sin_cos();
        let x = x0 * c + y0 * s;
        let y = z.cross(&x);
        Self { x, y, z }
    }

    /// World vector to frame coordinates.
    #[inline]
    fn local(&self, v: &V3) -> V3 {
        V3::new(self.x.dot(v), self.y.dot(v), self.z.dot(v))
    }
}

/// A primitive.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// A rectangle with centre, frame (`z` is the normal) and half sizes along `x` and `y`.
    Quad {
        /// Centre.
        center: V3,
        /// Orientation.
        frame: Frame,
        /// Half width along `frame.x` and half height along `frame.y`.
        half: [f32; 2],
    },
    /// A sphere.
    Sphere {
        /// Centre.
        center: V3,
        /// Radius.
        radius: f32,
        /// Orientation of the texture coordinates.
        frame: Frame,
    },
    /// An oriented box.
    Cuboid {
        /// Centre.
        center: V3,
        /// Orientation.
        frame: Frame,
        /// Half extents along the frame's axes.
        half: [f32; 3],
    },
    /// A capped cylinder whose axis is `frame.z`.
    Cylinder {
        /// Centre (half way along the axis).
        center: V3,
        /// Orientation.
        frame: Frame,
        /// Radius.
        radius: f32,
        /// Half the length along the axis.
        half_height: f32,
    },
}

impl Shape {
    /// A sphere bounding the shape (centre, radius).
    pub fn bounding_sphere(&self) -> (V3, f32) {
        match *self {
            Shape::Quad { center, half, .. } => {
                (center, (half[0] * half[0] + half[1] * half[1]).sqrt())
            }
            Shape::Sphere { center, radius, .. } => (center, radius),
            Shape::Cuboid { center, half, .. } => {
                (center, (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt())
            }
            Shape::Cylinder { center, radius, half_height, .. } => {
                (center, (radius * radius + half_height * half_height).sqrt())
            }
        }
    }

    /// Eight points whose convex hull contains the shape.
    pub fn hull_corners(&self) -> [V3; 8] {
        let (center, ex, ey, ez) = match *self {
            Shape::Quad { center, frame, half } => {
                (center, frame.x * half[0], frame.y * half[1], V3::zeros())
            }
            Shape::Sphere { center, radius, .. } => {
                (center, V3::x() * radius, V3::y() * radius, V3::z() * radius)
            }
            Shape::Cuboid { center, frame, half } => {
                (center, frame.x * half[0], frame.y * half[1], frame.z * half[2])
            }
            Shape::Cylinder { center, frame, radius, half_height } => {
                (center, frame.x * radius, frame.y * radius, frame.z * half_height)
            }
        };
        let mut out = [center; 8];
        for (i, p) in out.iter_mut().enumerate() {
            let sx = if i & 1 == 0 { -1.0 } else { 1.0 };
            let sy = if i & 2 == 0 { -1.0 } else { 1.0 };
            let sz = if i & 4 == 0 { -1.0 } else { 1.0 };
            *p = center + ex * sx + ey * sy + ez * sz;
        }
        out
    }

    /// The nearest hit with `s_min < s < s_max`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, s_min: f32, s_max: f32) -> Option<Hit> {
        match *self {
            Shape::Quad { center, frame, half } => {
                let denom = frame.z.dot(&ray.d);
                if denom.abs() < 1e-12 {
                    return None;
                }
                let s = frame.z.dot(&(center - ray.o)) / denom;
                if !(s > s_min && s < s_max) {
                    return None;
                }
                let p = ray.o + ray.d * s - center;
                let a = frame.x.dot(&p);
                let b = frame.y.dot(&p);
                if a.abs() > half[0] || b.abs() > half[1] {
                    return None;
                }
                Some(Hit { s, normal: frame.z, uv: [a, b], part: 0 })
            }
            Shape::Sphere { center, radius, frame } => {
                let oc = ray.o - center;
                let a = ray.d.dot(&ray.d);
                let b = oc.dot(&ray.d);
                let c = oc.dot(&oc) - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let mut s = (-b - sq) / a;
                if s.is_nan() || s <= s_min {
                    s = (-b + sq) / a;
                }
                if !(s > s_min && s < s_max) {
                    return None;
                }
                let n = (oc + ray.d * s) / radius;
                let l = frame.local(&n);
                let u = l.y.atan2(l.x) * radius;
                let v = l.z.clamp(-1.0, 1.0).acos() * radius;
                Some(Hit { s, normal: n, uv: [u, v], part: 0 })
            }
            Shape::Cuboid { center, frame, half } => {
                let o = frame.local(&(ray.o - center));
                let d = frame.local(&ray.d);
                let mut s_near = s_min;
                let mut s_far = s_max;
                let mut axis_near = usize::MAX;
                let mut axis_far = usize::MAX;
                for i in 0..3 {
                    let inv = 1.0 / d[i];
                    let mut s0 = (-half[i] - o[i]) * inv;
                    let mut s1 = (half[i] - o[i]) * inv;
                    if s0 > s1 {
                        std::mem::swap(&mut s0, &mut s1);
                    }
                    if s0 > s_near {
                        s_near = s0;
                        axis_near = i;
                    }
                    if s1 < s_far {
                        s_far = s1;
                        axis_far = i;
                    }
                    if s_near > s_far {
                        return None;
                    }
                }
                // Entering hit when the ray starts outside, else the exit (inside a room).
                let (s, axis) =
                    if axis_near != usize::MAX { (s_near, axis_near) } else { (s_far, axis_far) };
                if axis == usize::MAX || !(s > s_min && s < s_max) {
                    return None;
                }
                let p = o + d * s;
                let (normal, uv) = match axis {
                    0 => (frame.x, [p.y + 3.0 * half[1], p.z]),
                    1 => (frame.y, [p.x, p.z + 5.0 * half[2]]),
                    _ => (frame.z, [p.x + 7.0 * half[0], p.y]),
                };
                let part = axis as u8 + if p[axis] > 0.0 { 3 } else { 0 };
                Some(Hit { s, normal, uv, part })
            }
            Shape::Cylinder { center, frame, radius, half_height } => {
                let o = frame.local(&(ray.o - center));
                let d = frame.local(&ray.d);
                let mut best: Option<Hit> = None;
                let mut s_best = s_max;
                // Side.
                let a = d.x * d.x + d.y * d.y;
                if a > 1e-12 {
                    let b = o.x * d.x + o.y * d.y;
                    let c = o.x * o.x + o.y * o.y - radius * radius;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for s in [(-b - sq) / a, (-b + sq) / a] {
                            if s > s_min && s < s_best {
                                let z = o.z + d.z * s;
                                if z.abs() <= half_height {
                                    let px = o.x + d.x * s;
                                    let py = o.y + d.y * s;
                                    let normal = (frame.x * px + frame.y * py) / radius;
                                    best = Some(Hit {
                                        s,
                                        normal,
                                        uv: [py.atan2(px) * radius, z],
                                        part: 0,
                                    });
                                    s_best = s;
                                    break;
                                }
                            }
                        }
                    }
                }
                // Caps.
                if d.z.abs() > 1e-12 {
                    for zc in [-half_height, half_height] {
                        let s = (zc - o.z) / d.z;
                        if s > s_min && s < s_best {
                            let px = o.x + d.x * s;
                            let py = o.y + d.y * s;
                            if px * px + py * py <= radius * radius {
                                let part = if zc > 0.0 { 2 } else { 1 };
                                best = Some(Hit {
                                    s,
                                    normal: frame.z,
                                    uv: [px, py + 4.0 * radius],
                                    part,
                                });
                                s_best = s;
                            }
                        }
                    }
                }
                best
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f32; 3], d: [f32; 3]) -> Ray {
        Ray { o: V3::from(o), d: V3::from(d) }
    }

    #[test]
    fn hits_are_at_the_known_distances() {
        let frame = Frame::from_z(V3::z(), 0.3);
        let r = ray([0.0, 0.0, -5.0], [0.0, 0.0, 1.0]);
        let sphere = Shape::Sphere { center: V3::zeros(), radius: 1.0, frame };
        assert!((sphere.intersect(&r, 0.0, 100.0).unwrap().s - 4.0).abs() < 1e-5);
        let quad = Shape::Quad { center: V3::new(0.0, 0.0, 2.0), frame, half: [1.0, 1.0] };
        assert!((quad.intersect(&r, 0.0, 100.0).unwrap().s - 7.0).abs() < 1e-5);
        let cube = Shape::Cuboid { center: V3::zeros(), frame, half: [0.5, 0.5, 0.5] };
        let h = cube.intersect(&r, 0.0, 100.0).unwrap();
        assert!((h.s - 4.5).abs() < 1e-5 && h.normal.z.abs() > 0.999);
        // From inside the box the exit face is hit (rooms are boxes seen from inside).
        let inside = ray([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]);
        let h = cube.intersect(&inside, 0.0, 100.0).unwrap();
        assert!((h.s - 0.5 / frame.x.x.abs().max(frame.y.x.abs())).abs() < 1e-5);
        let cyl = Shape::Cylinder { center: V3::zeros(), frame, radius: 1.0, half_height: 2.0 };
        assert!((cyl.intersect(&r, 0.0, 100.0).unwrap().s - 3.0).abs() < 1e-5);
        let side = ray([-5.0, 0.0, 0.5], [1.0, 0.0, 0.0]);
        assert!((cyl.intersect(&side, 0.0, 100.0).unwrap().s - 4.0).abs() < 1e-5);
        // Misses and the depth window.
        let miss = ray([3.0, 3.0, -5.0], [0.0, 0.0, 1.0]);
        for shape in [sphere, quad, cube, cyl] {
            assert!(shape.intersect(&miss, 0.0, 100.0).is_none());
            assert!(shape.intersect(&r, 0.0, 2.0).is_none());
        }
    }

    #[test]
    fn unnormalised_directions_give_depth() {
        let frame = Frame::from_z(V3::z(), 0.0);
        let quad = Shape::Quad { center: V3::new(0.0, 0.0, 10.0), frame, half: [100.0, 100.0] };
        let h = quad.intersect(&ray([0.0; 3], [0.5, -0.2, 1.0]), 0.0, 1e9).unwrap();
        assert!((h.s - 10.0).abs() < 1e-4);
    }
}
