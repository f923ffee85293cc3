//! The SQLite side of [`super`]: COLMAP's schema, and the rows written into a new database in
//! one transaction (blobs little-endian, matrices row-major, as COLMAP reads them).

use std::path::Path;

use nalgebra::Matrix3;
use rusqlite::{Connection, params};

use super::{CALIBRATED, DatabaseImage, Keypoints, PairRows, SENSOR_CAMERA};

/// COLMAP's schema (3.12 and later), as its own `Database` creates it.
const SCHEMA: &str = "
CREATE TABLE rigs (rig_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    ref_sensor_id INTEGER NOT NULL, ref_sensor_type INTEGER NOT NULL);
CREATE TABLE rig_sensors (rig_id INTEGER NOT NULL, sensor_id INTEGER NOT NULL,
    sensor_type INTEGER NOT NULL, sensor_from_rig BLOB,
    FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);
CREATE TABLE cameras (camera_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    model INTEGER NOT NULL, width INTEGER NOT NULL, height INTEGER NOT NULL, params BLOB,
    prior_focal_length INTEGER NOT NULL);
CREATE TABLE frames (frame_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    rig_id INTEGER NOT NULL, FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);
CREATE TABLE frame_data (frame_id INTEGER NOT NULL, data_id INTEGER NOT NULL,
    sensor_id INTEGER NOT NULL, sensor_type INTEGER NOT NULL,
    FOREIGN KEY(frame_id) REFERENCES frames(frame_id) ON DELETE CASCADE);
CREATE TABLE images (image_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    name TEXT NOT NULL UNIQUE, camera_id INTEGER NOT NULL,
    CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),
    FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));
CREATE TABLE pose_priors (pose_prior_id INTEGER PRIMARY KEY NOT NULL,
    corr_data_id INTEGER NOT NULL, corr_sensor_id INTEGER NOT NULL,
    corr_sensor_type INTEGER NOT NULL, position BLOB, position_covariance BLOB, gravity BLOB,
    coordinate_system INTEGER NOT NULL);
CREATE TABLE keypoints (image_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL,
    cols INTEGER NOT NULL, data BLOB,
    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE descriptors (image_id INTEGER PRIMARY KEY NOT NULL, type INTEGER NOT NULL,
    rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB,
    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE matches (pair_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL,
    cols INTEGER NOT NULL, data BLOB);
CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY NOT NULL,
    rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB, config INTEGER NOT NULL,
    F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB, camera1 BLOB, camera2 BLOB);
CREATE UNIQUE INDEX index_name ON images(name);
";

/// Little-endian bytes of `values`.
fn f64_blob(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values.into_iter().flat_map(f64::to_le_bytes).collect()
}

/// Row-major little-endian bytes of a 3x3 matrix (COLMAP's blobs are row-major).
fn matrix_blob(m: &Matrix3<f64>) -> Vec<u8> {
    f64_blob((0..3).flat_map(|r| (0..3).map(move |c| m[(r, c)])))
}

/// Why filling the temporary database failed.
pub(super) enum Fill {
    Io(std::io::Error),
    Sql(rusqlite::Error),
}

impl From<std::io::Error> for Fill {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

/// Writes the schema and every row into a new database at `temp`, in one transaction.
pub(super) fn fill(
    temp: &Path,
    images: &[DatabaseImage],
    cameras: &[(i64, Vec<f64>, i64)],
    kps: &[Keypoints],
    rows: &[PairRows],
) -> Result<(), Fill> {
    let sql = Fill::Sql;
    let id = |i: usize| i as i64 + 1;
    let mut db = Connection::open(temp).map_err(sql)?;
    db.execute_batch(SCHEMA).map_err(sql)?;
    let tx = db.transaction().map_err(sql)?;
    {
        let mut camera =
            tx.prepare("INSERT INTO cameras VALUES (?1, ?2, ?3, ?4, ?5, ?6)").map_err(sql)?;
        let mut rig = tx.prepare("INSERT INTO rigs VALUES (?1, ?2, ?3)").map_err(sql)?;
        let mut frame = tx.prepare("INSERT INTO frames VALUES (?1, ?2)").map_err(sql)?;
        let mut frame_data =
            tx.prepare("INSERT INTO frame_data VALUES (?1, ?2, ?3, ?4)").map_err(sql)?;
        let mut image = tx.prepare("INSERT INTO images VALUES (?1, ?2, ?3)").map_err(sql)?;
        let mut keypoints =
            tx.prepare("INSERT INTO keypoints VALUES (?1, ?2, 2, ?3)").map_err(sql)?;
        for (i, (im, (model, cam_params, prior))) in images.iter().zip(cameras).enumerate() {
            let k = id(i);
            let blob = f64_blob(cam_params.iter().copied());
            let (w, h) = (im.size.width, im.size.height);
            camera.execute(params![k, model, w, h, blob, prior]).map_err(sql)?;
            rig.execute(params![k, k, SENSOR_CAMERA]).map_err(sql)?;
            frame.execute(params![k, k]).map_err(sql)?;
            frame_data.execute(params![k, k, k, SENSOR_CAMERA]).map_err(sql)?;
            image.execute(params![k, im.name, k]).map_err(sql)?;
            let points = &kps[i].points;
            let blob: Vec<u8> = points.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
            keypoints.execute(params![k, points.len() as i64, blob]).map_err(sql)?;
        }
        let mut matches = tx.prepare("INSERT INTO matches VALUES (?1, ?2, 2, ?3)").map_err(sql)?;
        let mut geometry = tx
            .prepare(
                "INSERT INTO two_view_geometries (pair_id, rows, cols, data, config, F, E, \
                 H, qvec, tvec) VALUES (?1, ?2, 2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .map_err(sql)?;
        let index_blob = |m: &[[u32; 2]]| -> Vec<u8> {
            m.iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
        };
        for r in rows {
            let n = r.matches.len() as i64;
            matches.execute(params![r.pair_id, n, index_blob(&r.matches)]).map_err(sql)?;
            let e = if r.config == CALIBRATED { matrix_blob(&r.e) } else { Vec::new() };
            geometry
                .execute(params![
                    r.pair_id,
                    r.inliers.len() as i64,
                    index_blob(&r.inliers),
                    r.config,
                    matrix_blob(&r.f),
                    e,
                    matrix_blob(&Matrix3::zeros()),
                    f64_blob(r.q),
                    f64_blob(r.t),
                ])
                .map_err(sql)?;
        }
    }
    tx.commit().map_err(sql)?;
    db.close().map_err(|(_, e)| sql(e))?;
    Ok(())
}
