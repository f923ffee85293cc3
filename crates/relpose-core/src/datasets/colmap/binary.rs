//! COLMAP's binary model files: `cameras.bin`, `images.bin`, `points3D.bin` (little-endian).

use super::*;

/// A little-endian reader over a whole file; errors name the byte offset.
struct Reader<'a> {
    path: &'a Path,
    bytes: Vec<u8>,
    pos: usize,
}

impl<'a> Reader<'a> {
    fn open(path: &'a Path) -> Result<Self, DatasetError> {
        let bytes = crate::io::read_bounded(path).map_err(|e| DatasetError::io(path, e))?;
        Ok(Self { path, bytes, pos: 0 })
    }

    fn error(&self, message: String) -> DatasetError {
        DatasetError::parse(self.path, 0, format!("at byte {}: {message}", self.pos))
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], DatasetError> {
        let end = self.pos.checked_add(N).filter(|e| *e <= self.bytes.len());
        let Some(end) = end else {
            return Err(self.error(format!("the file ends early, expected {what}")));
        };
        let mut out = [0u8; N];
        out.copy_from_slice(&self.bytes[self.pos..end]);
        self.pos = end;
        Ok(out)
    }

    fn u64(&mut self, what: &str) -> Result<u64, DatasetError> {
        self.take::<8>(what).map(u64::from_le_bytes)
    }

    fn i32(&mut self, what: &str) -> Result<i32, DatasetError> {
        self.take::<4>(what).map(i32::from_le_bytes)
    }

    fn u32(&mut self, what: &str) -> Result<u32, DatasetError> {
        self.take::<4>(what).map(u32::from_le_bytes)
    }

    fn f64(&mut self, what: &str) -> Result<f64, DatasetError> {
        let v = self.take::<8>(what).map(f64::from_le_bytes)?;
        if v.is_finite() { Ok(v) } else { Err(self.error(format!("{what} is {v}"))) }
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), DatasetError> {
        match self.pos.checked_add(n).filter(|e| *e <= self.bytes.len()) {
            Some(end) => {
                self.pos = end;
                Ok(())
            }
            None => Err(self.error(format!("the file ends early, expected {what}"))),
        }
    }

    /// A count of records of at least `min_bytes` each, checked against the bytes left.
    fn count(&mut self, min_bytes: usize, what: &str) -> Result<usize, DatasetError> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.pos) as u64;
        if n.checked_mul(min_bytes as u64).is_none_or(|need| need > left) {
            return Err(self.error(format!(
                "{what} {n} needs at least {min_bytes} bytes each, {left} bytes are left"
            )));
        }
        Ok(n as usize)
    }

    fn name(&mut self) -> Result<String, DatasetError> {
        let rest = &self.bytes[self.pos..];
        let Some(len) = rest.iter().position(|b| *b == 0) else {
            return Err(self.error("an image name has no terminating NUL".into()));
        };
        let name = std::str::from_utf8(&rest[..len])
            .map_err(|_| self.error("an image name is not UTF-8".into()))?
            .to_string();
        if name.is_empty() {
            return Err(self.error("an image name is empty".into()));
        }
        self.pos += len + 1;
        Ok(name)
    }

    fn finish(&self) -> Result<(), DatasetError> {
        if self.pos == self.bytes.len() {
            Ok(())
        } else {
            Err(self.error(format!("{} bytes follow the last record", self.bytes.len() - self.pos)))
        }
    }
}

pub(super) fn cameras(path: &Path) -> Result<HashMap<u32, ColmapCamera>, DatasetError> {
    let mut r = Reader::open(path)?;
    let n = r.count(24, "camera count")?;
    let mut out = HashMap::new();
    for _ in 0..n {
        let cam_id = r.u32("a camera id")?;
        let model_id = r.i32("a camera model id")?;
        let model = CameraModel::from_id(model_id)
            .ok_or_else(|| r.error(format!("unknown camera model id {model_id}")))?;
        let w = r.u64("a width")?;
        let h = r.u64("a height")?;
        let params = (0..model.params.len())
            .map(|_| r.f64("a camera parameter"))
            .collect::<Result<_, _>>()?;
        let cam = camera(path, 0, model, w, h, params).map_err(|e| match e {
            DatasetError::Parse { message, .. } => r.error(format!("camera {cam_id}: {message}")),
            e => e,
        })?;
        if out.insert(cam_id, cam).is_some() {
            return Err(r.error(format!("camera id {cam_id} appears twice")));
        }
    }
    r.finish()?;
    Ok(out)
}

pub(super) fn images(path: &Path) -> Result<BTreeMap<u32, ColmapImage>, DatasetError> {
    let mut r = Reader::open(path)?;
    // id, 7 doubles, camera id, a name of at least one byte and its NUL, a point count.
    let n = r.count(4 + 56 + 4 + 2 + 8, "image count")?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let image_id = r.u32("an image id")?;
        let mut v = [0.0; 7];
        for x in &mut v {
            *x = r.f64("a pose number")?;
        }
        let camera_id = r.u32("a camera id")?;
        let name = r.name()?;
        let points = r.count(24, "2D point count")?;
        r.skip(points * 24, "the 2D points")?;
        let image = ColmapImage {
            id: image_id,
            name,
            camera_id,
            q: [v[0], v[1], v[2], v[3]],
            t: [v[4], v[5], v[6]],
            at: (path.to_path_buf(), 0),
        };
        if out.insert(image_id, image).is_some() {
            return Err(r.error(format!("image id {image_id} appears twice")));
        }
    }
    r.finish()?;
    Ok(out)
}

pub(super) fn points(
    path: &Path,
    images: &BTreeMap<u32, ColmapImage>,
) -> Result<Tracks, DatasetError> {
    let mut r = Reader::open(path)?;
    // id, xyz, rgb, error, track length.
    let n = r.count(8 + 24 + 3 + 8 + 8, "point count")?;
    let mut out = Vec::new();
    let mut point_ids = std::collections::HashSet::with_capacity(n);
    for _ in 0..n {
        let point_id = r.u64("a point id")?;
        if !point_ids.insert(point_id) {
            return Err(r.error(format!("point3D id {point_id} appears twice")));
        }
        let x = Vector3::new(r.f64("x")?, r.f64("y")?, r.f64("z")?);
        r.skip(3, "a colour")?;
        r.f64("an error")?;
        let len = r.count(8, "track length")?;
        let mut ids = Vec::new();
        for _ in 0..len {
            let image = r.u32("a track's image id")?;
            r.u32("a track's point index")?;
            if !images.contains_key(&image) {
                return Err(
                    r.error(format!("a track names image {image}, which the model does not have"))
                );
            }
            if !ids.contains(&image) {
                ids.push(image);
            }
        }
        out.push((x, ids));
    }
    r.finish()?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use crate::datasets::colmap::read;
    use crate::datasets::colmap::tests::fixture;

    #[test]
    fn a_binary_models_bad_pose_names_the_image_not_line_0() {
        let d = tempfile::tempdir().unwrap();
        let src = fixture("1");
        for f in ["cameras.bin", "images.bin"] {
            std::fs::copy(src.join(f), d.path().join(f)).unwrap();
        }
        let images = d.path().join("images.bin");
        let mut bytes = std::fs::read(&images).unwrap();
        // The first image's quaternion (after the count and its id): 1e-300 in every part.
        for i in 0..4 {
            let at = 8 + 4 + 8 * i;
            bytes[at..at + 8].copy_from_slice(&1e-300f64.to_le_bytes());
        }
        std::fs::write(&images, &bytes).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.bin: image ") && !msg.contains(":0"), "{msg}");
    }

    #[test]
    fn bad_binary_input_names_the_byte() {
        let d = tempfile::tempdir().unwrap();
        let src = fixture("1");
        for f in ["cameras.bin", "images.bin", "points3D.bin"] {
            std::fs::copy(src.join(f), d.path().join(f)).unwrap();
        }
        let images = d.path().join("images.bin");
        let good = std::fs::read(&images).unwrap();
        // A huge image count is refused before any loop.
        let mut bad = good.clone();
        bad[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(&images, &bad).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(
            msg.contains("images.bin") && msg.contains("at byte 8") && msg.contains("image count"),
            "{msg}"
        );
        // Truncated, and trailing bytes.
        std::fs::write(&images, &good[..good.len() - 5]).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("images.bin"));
        let mut longer = good.clone();
        longer.push(0);
        std::fs::write(&images, &longer).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("1 bytes follow"));
        // An unknown camera model id.
        std::fs::write(&images, &good).unwrap();
        let cameras = d.path().join("cameras.bin");
        let mut cams = std::fs::read(&cameras).unwrap();
        cams[12..16].copy_from_slice(&99i32.to_le_bytes());
        std::fs::write(&cameras, &cams).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("cameras.bin") && msg.contains("model id 99"), "{msg}");
    }
}
