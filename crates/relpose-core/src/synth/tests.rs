//! Tests of the generator as a whole: geometry against ground truth, determinism.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

use super::shape::{Frame, Shape, V3};
use super::world::Gloss;
use super::world::{Material, Surface};
use super::*;
use crate::pose::Pose;

fn small_config() -> SynthConfig {
    SynthConfig::default().with_size(ImageSize::new(96, 72)).with_procedural_textures(6)
}

/// A plane of one colour behind a red sphere and a green box.
/// A world of `surfaces` on black, lit along +z (from behind a camera at the origin that
/// looks along +z), matte.
fn lit_world(surfaces: Vec<Surface>, light: f32, ambient: f32) -> World {
    World {
        surfaces,
        light_dir: V3::new(0.0, 0.0, -1.0),
        light,
        ambient,
        background: [0.0; 3],
        up: -Vector3::y(),
        metres_per_unit: 1.0,
        gloss: None,
    }
}

fn known_world() -> World {
    let frame = Frame::from_z(V3::z(), 0.0);
    lit_world(
        vec![
            Surface {
                shape: Shape::Quad { center: V3::new(0.0, 0.0, 10.0), frame, half: [50.0, 50.0] },
                material: Material::flat([0.1, 0.1, 0.8]),
            },
            Surface {
                shape: Shape::Sphere { center: V3::new(-1.0, 0.0, 6.0), radius: 1.0, frame },
                material: Material::flat([0.9, 0.1, 0.1]),
            },
            Surface {
                shape: Shape::Cuboid {
                    center: V3::new(1.5, 0.5, 7.0),
                    frame,
                    half: [0.6, 0.6, 0.6],
                },
                material: Material::flat([0.1, 0.9, 0.1]),
            },
        ],
        0.0,
        1.0,
    )
}

#[test]
fn known_points_project_to_their_colour_and_depth() {
    let bank = TextureBank::new(0, 1, None).unwrap();
    let size = ImageSize::new(160, 120);
    for (yaw, roll) in [(0.0, 0.0), (0.15, 0.5), (-0.1, std::f64::consts::FRAC_PI_2)] {
        // A camera at the origin looking along +z, turned a little; K anisotropic (squashed).
        let rot = UnitQuaternion::from_euler_angles(0.0, yaw, 0.0)
            * UnitQuaternion::from_euler_angles(0.0, 0.0, roll);
        let pose = Pose::from_center(rot.inverse(), &Vector3::new(0.2, -0.1, 0.0));
        let k = nalgebra::Matrix3::new(150.0, 0.0, 81.3, 0.0, 110.0, 58.7, 0.0, 0.0, 1.0);
        let camera = Camera::new(k, pose).unwrap();
        let world = known_world();
        let image = render(
            &world,
            &bank,
            &camera,
            size,
            &RenderOptions { supersample: 3, ..RenderOptions::default() },
        );
        let depth = render_depth(&world, &camera, size);
        let cases = [
            (Vector3::new(-1.0, 0.0, 5.0), [0.9, 0.1, 0.1]), // front of the sphere
            (Vector3::new(1.5, 0.5, 6.4), [0.1, 0.9, 0.1]),  // front face of the box
            (Vector3::new(2.0, -2.5, 10.0), [0.1, 0.1, 0.8]), // the plane
        ];
        for (point, colour) in cases {
            let uv = camera.project(&point).unwrap();
            let (x, y) = (uv.x.round() as u32, uv.y.round() as u32);
            assert!(x < size.width && y < size.height, "{uv} outside");
            let px = image.get_pixel(x, y).0;
            for c in 0..3 {
                assert!(
                    (f64::from(px[c]) / 255.0 - colour[c]).abs() < 0.02,
                    "pixel {px:?} for {colour:?} at {uv}"
                );
            }
            // The depth at the nearest pixel centre is that of the point, up to the change of
            // depth over half a pixel on these surfaces.
            let z = camera.pose.apply(&point).z;
            let d = f64::from(depth[(y * size.width + x) as usize]);
            assert!((d - z).abs() < 0.05 * z, "depth {d} vs {z}");
            // Unprojecting the pixel at its rendered depth lands on the surface.
            let back = camera.unproject(&Vector2::new(f64::from(x), f64::from(y)), d);
            assert!(
                (camera.project(&back).unwrap() - Vector2::new(f64::from(x), f64::from(y))).norm()
                    < 1e-6
            );
        }
    }
}

/// Unprojects pixels of A with their depth, projects them into B and compares with B's
/// depth around that pixel. Returns (share that agree, share that B sees through): a point
/// of a surface may be hidden in B (B's depth smaller) but B can never see past it.
fn depth_agreement(sample: &PairSample, world: &World, size: ImageSize) -> (f64, f64) {
    let da = render_depth(world, &sample.camera_a, size);
    let db = render_depth(world, &sample.camera_b, size);
    let (w, h) = (size.width as i64, size.height as i64);
    let (mut agree, mut through, mut total) = (0usize, 0usize, 0usize);
    for y in (0..size.height).step_by(2) {
        for x in (0..size.width).step_by(2) {
            let d = f64::from(da[(y * size.width + x) as usize]);
            if !d.is_finite() {
                continue;
            }
            let p = sample.camera_a.unproject(&Vector2::new(f64::from(x), f64::from(y)), d);
            let Some(uv) = sample.camera_b.project(&p) else { continue };
            let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
            if u < 1 || v < 1 || u >= w - 1 || v >= h - 1 {
                continue;
            }
            total += 1;
            let zb = sample.camera_b.pose.apply(&p).z;
            let around: Vec<f64> = (-1..=1)
                .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                .map(|(dx, dy)| f64::from(db[((v + dy) * w + u + dx) as usize]))
                .collect();
            if around.iter().any(|z| (z - zb).abs() < 0.015 * zb) {
                agree += 1;
            } else if around.iter().all(|z| *z > 1.02 * zb) {
                through += 1;
            }
        }
    }
    assert!(total > 50, "too few pixels of A project into B: {total}");
    (agree as f64 / total as f64, through as f64 / total as f64)
}

#[test]
fn views_of_every_rig_agree_on_depth() {
    let check = |sampler: &SceneSampler, index: u64, what: &str| {
        let sample = sampler.sample(index).unwrap();
        let (scene, _, _) = sampler.sample_scene(index).unwrap();
        let (agree, through) = depth_agreement(&sample, &scene.world, sampler.config().size);
        // A point of A may be hidden from B by an occluder (the lowest share measured on these
        // samples is 0.68, DTU-49 sample 0), but B never sees through a surface.
        assert!(
            agree > 0.6 && through < 0.01,
            "{what} sample {index}: {agree} agree, {through} seen through"
        );
    };
    for rig in [RigChoice::Dtu49, RigChoice::Dtu64, RigChoice::Ring, RigChoice::Cap] {
        let sampler =
            SceneSampler::new(small_config().with_family(Family::Object).with_rig(rig)).unwrap();
        for index in 0..4 {
            check(&sampler, index, &format!("{rig:?}"));
        }
    }
    for family in [Family::Free, Family::Forward, Family::Handheld] {
        let sampler = SceneSampler::new(small_config().with_family(family)).unwrap();
        for index in 0..6 {
            check(&sampler, index, &format!("{family:?}"));
        }
    }
}

#[test]
fn forward_motion_moves_along_the_optical_axis_and_handheld_mostly_turns() {
    // Forward/backward motion: the translation direction lies near +-z of the cameras
    // (within 30 degrees for most pairs), which free motion around a point rarely gives.
    let sampler = SceneSampler::new(small_config().with_family(Family::Forward)).unwrap();
    let samples = sampler.batch(0, 16).unwrap();
    let along = samples.iter().filter(|s| s.relative.direction.z.abs() > 30f64.to_radians().cos());
    assert!(along.count() >= 12, "forward pairs whose t is within 30 degrees of the axis");
    assert!(samples.iter().all(|s| s.tag.rig == RigKind::Forward));
    let backward = samples.iter().filter(|s| s.relative.direction.z > 0.0).count();
    assert!((3..=13).contains(&backward), "both directions drawn: {backward} of 16 backward");
    // Hand-held: baselines 0.5-5 % of the viewing distance.
    let sampler = SceneSampler::new(small_config().with_family(Family::Handheld)).unwrap();
    for s in sampler.batch(0, 8).unwrap() {
        assert_eq!(s.tag.rig, RigKind::Handheld);
        assert!(s.tag.baseline > 0.004 && s.tag.baseline < 0.06, "baseline {}", s.tag.baseline);
    }
}

#[test]
fn relative_pose_and_intrinsics_are_consistent() {
    let sampler = SceneSampler::new(small_config()).unwrap();
    for sample in sampler.batch(0, 12).unwrap() {
        let rel = RelativePose::between(&sample.camera_a.pose, &sample.camera_b.pose).unwrap();
        assert!(rel.rotation.angle_to(&sample.relative.rotation) < 1e-12);
        let x = Vector3::new(0.3, 0.1, 2.0);
        let xb = sample.camera_b.pose.apply(&sample.camera_a.pose.inverse().apply(&x));
        let rx = sample.relative.rotation * x;
        // xb - R x is parallel to t.
        let diff = (xb - rx).normalize();
        assert!((diff - sample.relative.direction.into_inner()).norm() < 1e-9);
        assert!(sample.relative.q_wxyz()[0] >= 0.0);
        assert!((sample.tag.rotation_deg - sample.relative.rotation_angle_deg()).abs() < 1e-12);
        assert!(sample.tag.baseline > 0.0 && sample.tag.baseline_m > 0.0);
        for cam in [sample.camera_a, sample.camera_b] {
            assert!(
                cam.k[(0, 2)] > 0.0
                    && cam.k[(0, 2)] < 96.0
                    && cam.k[(1, 2)] > 0.0
                    && cam.k[(1, 2)] < 72.0
            );
        }
        assert_eq!(sample.image_a.dimensions(), (96, 72));
    }
}

#[test]
fn samples_are_deterministic_and_batches_match_singles() {
    let sampler = SceneSampler::new(small_config().with_seed(42)).unwrap();
    let batch = sampler.batch(10, 4).unwrap();
    for s in &batch {
        let again = sampler.sample(s.index).unwrap();
        assert_eq!(again.image_a, s.image_a);
        assert_eq!(again.image_b, s.image_b);
        assert_eq!(again.camera_a, s.camera_a);
        assert_eq!(again.relative, s.relative);
    }
    let other = SceneSampler::new(small_config().with_seed(43)).unwrap().sample(10).unwrap();
    assert_ne!(other.image_a, batch[0].image_a);
    // A fresh sampler with the same config gives the same pixels.
    let fresh = SceneSampler::new(small_config().with_seed(42)).unwrap().sample(11).unwrap();
    assert_eq!(fresh.image_b, batch[1].image_b);
}

#[test]
fn textureless_share_is_respected_and_textureless_images_are_smooth() {
    let sampler = SceneSampler::new(
        small_config().with_family(Family::Object).with_textureless_share(1.0).with_noise(false),
    )
    .unwrap();
    let textured = SceneSampler::new(
        small_config().with_family(Family::Object).with_textureless_share(0.0).with_noise(false),
    )
    .unwrap();
    let energy = |img: &RgbImage| -> f64 {
        let (w, h) = img.dimensions();
        let mut e = 0.0;
        for y in 0..h {
            for x in 1..w {
                let a = img.get_pixel(x, y).0;
                let b = img.get_pixel(x - 1, y).0;
                e += (0..3).map(|c| (f64::from(a[c]) - f64::from(b[c])).abs()).sum::<f64>();
            }
        }
        e
    };
    let (mut flat, mut rich) = (0.0, 0.0);
    for i in 0..6 {
        let s = sampler.sample(i).unwrap();
        assert!(!s.tag.textured);
        flat += energy(&s.image_a);
        let t = textured.sample(i).unwrap();
        assert!(t.tag.textured);
        rich += energy(&t.image_a);
    }
    assert!(rich > 2.0 * flat, "textured {rich} vs textureless {flat}");
}

#[test]
fn bad_settings_are_errors() {
    assert!(SceneSampler::new(SynthConfig::default().with_size(ImageSize::new(0, 10))).is_err());
    assert!(SceneSampler::new(SynthConfig::default().with_textureless_share(1.5)).is_err());
    assert!(SceneSampler::new(SynthConfig::default().with_supersample(0)).is_err());
    let msg = "dtu50".parse::<RigChoice>().unwrap_err().to_string();
    assert!(msg.contains("dtu50") && msg.contains("dtu49"), "{msg}");
    assert!("room".parse::<Family>().is_err());
}

#[test]
fn photo_effects_change_the_pixels_only() {
    let plain = SceneSampler::new(small_config().with_family(Family::Free)).unwrap();
    let photo =
        SceneSampler::new(small_config().with_family(Family::Free).with_photo_effects(true))
            .unwrap();
    let mut changed = 0;
    for index in 0..6 {
        let (a, b) = (plain.sample(index).unwrap(), photo.sample(index).unwrap());
        assert_eq!((a.relative, a.camera_a, a.camera_b), (b.relative, b.camera_a, b.camera_b));
        assert_eq!(a.tag, b.tag);
        changed += usize::from(a.image_a != b.image_a) + usize::from(a.image_b != b.image_b);
    }
    // (a view may draw none of the effects)
    assert!(changed >= 8, "{changed} of 12 views changed");
    // off is the default and repeats itself
    assert_eq!(
        plain.sample(3).unwrap().image_a,
        SceneSampler::new(small_config().with_family(Family::Free))
            .unwrap()
            .sample(3)
            .unwrap()
            .image_a
    );
}

#[test]
fn specular_highlights_change_the_pixels_only() {
    let plain = SceneSampler::new(small_config().with_family(Family::Mixed)).unwrap();
    let glossy =
        SceneSampler::new(small_config().with_family(Family::Mixed).with_specular(true)).unwrap();
    let mut changed = 0;
    for index in 0..6 {
        let (a, b) = (plain.sample(index).unwrap(), glossy.sample(index).unwrap());
        assert_eq!((a.relative, a.camera_a, a.camera_b), (b.relative, b.camera_a, b.camera_b));
        assert_eq!(a.tag, b.tag);
        changed += usize::from(a.image_a != b.image_a) + usize::from(a.image_b != b.image_b);
        assert_eq!(b.image_a, glossy.sample(index).unwrap().image_a); // repeats itself
    }
    assert!(changed >= 8, "{changed} of 12 views changed");
}

#[test]
fn a_glossy_sphere_lit_from_the_camera_shines_at_its_centre_only() {
    // One sphere straight ahead, the light behind the camera: the mirror direction is the
    // sphere's centre, where the highlight adds strength x light; at the rim n.h ~ 0.
    let gloss = (0..1000u64)
        .map(|seed| Gloss { seed })
        .find(|g| {
            let (strength, exponent) = g.of(0);
            strength > 0.3 && exponent > 60.0
        })
        .unwrap();
    assert_eq!(Gloss { seed: 7 }.of(3), Gloss { seed: 7 }.of(3));
    let shares: Vec<(f32, f32)> = (0..400).map(|i| gloss.of(i)).collect();
    let matte = shares.iter().filter(|(s, _)| *s == 0.0).count();
    assert!((120..200).contains(&matte), "{matte} of 400 matte");
    assert!(
        shares
            .iter()
            .all(|&(s, e)| s == 0.0 || ((0.05..=0.6).contains(&s) && (8.0..=256.0).contains(&e)))
    );
    let frame = Frame::from_z(V3::z(), 0.0);
    let sphere = Surface {
        shape: Shape::Sphere { center: V3::new(0.0, 0.0, 6.0), radius: 2.0, frame },
        material: Material::flat([0.3, 0.3, 0.3]),
    };
    let mut world = lit_world(vec![sphere], 0.6, 0.1);
    let k = nalgebra::Matrix3::new(100.0, 0.0, 50.0, 0.0, 100.0, 50.0, 0.0, 0.0, 1.0);
    let camera = Camera::new(k, Pose::identity()).unwrap();
    let bank = TextureBank::new(0, 1, None).unwrap();
    let size = ImageSize::new(101, 101);
    let opts = RenderOptions { supersample: 1, ..RenderOptions::default() };
    let matte = render(&world, &bank, &camera, size, &opts);
    world.gloss = Some(gloss);
    let shiny = render(&world, &bank, &camera, size, &opts);
    let centre = (matte.get_pixel(50, 50).0[0], shiny.get_pixel(50, 50).0[0]);
    assert!(centre.1 >= centre.0.saturating_add(40), "centre {centre:?}");
    // near the rim (the sphere spans about 34 pixels a side from the centre)
    let rim = (matte.get_pixel(50, 82).0[0], shiny.get_pixel(50, 82).0[0]);
    assert!(rim.0 > 0 && rim.1.abs_diff(rim.0) <= 1, "rim {rim:?}");
}
