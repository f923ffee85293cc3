//! COLMAP's text model files: `cameras.txt`, `images.txt`, `points3D.txt`.

use super::*;
use crate::datasets::parse_numbers;

/// Non-comment lines with their 1-based numbers (empty lines kept: an image's point line
/// may be empty).
fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.starts_with('#'))
}

fn id(path: &Path, line: usize, tok: &str, what: &str) -> Result<u32, DatasetError> {
    let v = parse_count(path, line, tok)?;
    u32::try_from(v).map_err(|_| {
        DatasetError::parse(path, line, format!("{what} id {v} is larger than {}", u32::MAX))
    })
}

pub(super) fn cameras(path: &Path) -> Result<HashMap<u32, ColmapCamera>, DatasetError> {
    let text = read_text(path)?;
    let mut out = HashMap::new();
    for (no, line) in lines(&text).filter(|(_, l)| !l.is_empty()) {
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() < 4 {
            return Err(DatasetError::parse(
                path,
                no,
                format!(
                    "has {} fields, expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]",
                    toks.len()
                ),
            ));
        }
        let cam_id = id(path, no, toks[0], "camera")?;
        let model = CameraModel::from_name(toks[1]).ok_or_else(|| {
            DatasetError::parse(
                path,
                no,
                format!("unknown camera model '{}' (known: {})", toks[1], CameraModel::names()),
            )
        })?;
        let w = parse_count(path, no, toks[2])? as u64;
        let h = parse_count(path, no, toks[3])? as u64;
        let params = parse_numbers(path, no, &toks[4..].join(" "))?;
        if out.insert(cam_id, camera(path, no, model, w, h, params)?).is_some() {
            return Err(duplicate(path, no, "camera", cam_id));
        }
    }
    Ok(out)
}

pub(super) fn images(path: &Path) -> Result<BTreeMap<u32, ColmapImage>, DatasetError> {
    let text = read_text(path)?;
    let mut out = BTreeMap::new();
    let mut rows = lines(&text);
    while let Some((no, line)) = rows.next() {
        if line.is_empty() {
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() != 10 {
            return Err(DatasetError::parse(
                path,
                no,
                format!(
                    "has {} fields, expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME \
                     (a name without spaces)",
                    toks.len()
                ),
            ));
        }
        let image_id = id(path, no, toks[0], "image")?;
        let v = parse_numbers(path, no, &toks[1..8].join(" "))?;
        let camera_id = id(path, no, toks[8], "camera")?;
        // The points line follows, possibly empty: X Y POINT3D_ID triples.
        if let Some((pno, points)) = rows.next() {
            let n = points.split_whitespace().count();
            if !n.is_multiple_of(3) {
                return Err(DatasetError::parse(
                    path,
                    pno,
                    format!(
                        "image {image_id}'s point line has {n} fields, not X Y POINT3D_ID \
                         triples"
                    ),
                ));
            }
        }
        let image = ColmapImage {
            id: image_id,
            name: toks[9].to_string(),
            camera_id,
            q: [v[0], v[1], v[2], v[3]],
            t: [v[4], v[5], v[6]],
            at: (path.to_path_buf(), no),
        };
        if out.insert(image_id, image).is_some() {
            return Err(duplicate(path, no, "image", image_id));
        }
    }
    Ok(out)
}

pub(super) fn points(
    path: &Path,
    images: &BTreeMap<u32, ColmapImage>,
) -> Result<Tracks, DatasetError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    let mut point_ids = std::collections::HashSet::new();
    for (no, line) in lines(&text).filter(|(_, l)| !l.is_empty()) {
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() < 8 || !(toks.len() - 8).is_multiple_of(2) {
            return Err(DatasetError::parse(
                path,
                no,
                format!(
                    "has {} fields, expected POINT3D_ID X Y Z R G B ERROR and (IMAGE_ID \
                     POINT2D_IDX) pairs",
                    toks.len()
                ),
            ));
        }
        let point_id = parse_count(path, no, toks[0])?;
        if !point_ids.insert(point_id) {
            return Err(DatasetError::parse(
                path,
                no,
                format!("point3D id {point_id} appears twice"),
            ));
        }
        let v = parse_numbers(path, no, &toks[1..8].join(" "))?;
        let mut ids = Vec::with_capacity((toks.len() - 8) / 2);
        for pair in toks[8..].chunks(2) {
            let image = id(path, no, pair[0], "image")?;
            parse_count(path, no, pair[1])?;
            if !images.contains_key(&image) {
                return Err(unknown_image(path, no, image));
            }
            if !ids.contains(&image) {
                ids.push(image);
            }
        }
        out.push((Vector3::new(v[0], v[1], v[2]), ids));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use crate::datasets::colmap::read;
    use crate::datasets::colmap::tests::write_model;

    #[test]
    fn bad_text_input_names_file_line_and_value() {
        let d = tempfile::tempdir().unwrap();
        let err = |camera: &str| {
            write_model(d.path(), camera);
            read(d.path()).unwrap_err().to_string()
        };
        let msg = err("1 PINHOLE 100 80 100 100 50");
        assert!(
            msg.contains("cameras.txt:2") && msg.contains("4 parameters") && msg.contains("got 3"),
            "{msg}"
        );
        let msg = err("1 KANNALA 100 80 1 2 3");
        assert!(msg.contains("cameras.txt:2") && msg.contains("'KANNALA'"), "{msg}");
        let msg = err("1 PINHOLE 0 80 100 100 50 40");
        assert!(msg.contains("width 0"), "{msg}");
        let msg = err("1 PINHOLE 100 80 -100 100 50 40");
        assert!(msg.contains("cameras.txt:2") && msg.contains("focal"), "{msg}");
        let msg = err("1 PINHOLE 100 80 nan 100 50 40");
        assert!(msg.contains("'nan'"), "{msg}");
        let msg = err("2 PINHOLE 100 80 100 100 50 40");
        assert!(msg.contains("images.txt:2") && msg.contains("camera 1"), "{msg}");
        write_model(d.path(), "1 PINHOLE 100 80 100 100 50 40");
        let images = d.path().join("images.txt");
        let good = std::fs::read_to_string(&images).unwrap();
        std::fs::write(&images, good.replace("1 1 0 0 0", "1 0 0 0 0")).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.txt:2") && msg.contains("quaternion"), "{msg}");
        std::fs::write(&images, good.replace("10 20 -1", "10 20")).unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("images.txt:3") && msg.contains("2 fields"), "{msg}");
        std::fs::write(&images, good.replace("2 0.99", "1 0.99")).unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("image id 1 appears twice"));
        std::fs::write(&images, &good).unwrap();
        std::fs::write(d.path().join("points3D.txt"), "1 0 0 5 1 2 3 0.5 1 0 3 0\n").unwrap();
        let msg = read(d.path()).unwrap_err().to_string();
        assert!(msg.contains("points3D.txt:1") && msg.contains("image 3"), "{msg}");
        std::fs::write(d.path().join("points3D.txt"), "1 0 0 5 1 2 3 0.5 1 0 2\n").unwrap();
        assert!(read(d.path()).unwrap_err().to_string().contains("points3D.txt:1"));
    }
}
