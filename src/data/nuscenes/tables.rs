//! The nuScenes JSON tables the protocol reads, parsed once and indexed.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::data::DataError;
use crate::geometry::Pose;

/// The tables read, in the order they are loaded.
pub const TABLES: [&str; 9] = [
    "scene",
    "sample",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "sample_data",
    "category",
    "instance",
    "sample_annotation",
];

/// The LiDAR channel of the protocol.
pub(super) const LIDAR_CHANNEL: &str = "LIDAR_TOP";

#[derive(Deserialize)]
struct SceneRec {
    token: String,
    name: String,
}

#[derive(Deserialize)]
struct SampleRec {
    token: String,
    scene_token: String,
}

#[derive(Deserialize)]
struct SensorRec {
    token: String,
    channel: String,
}

#[derive(Deserialize)]
struct CalibratedSensorRec {
    token: String,
    sensor_token: String,
    translation: [f64; 3],
    rotation: [f64; 4],
}

#[derive(Deserialize)]
struct EgoPoseRec {
    token: String,
    translation: [f64; 3],
    rotation: [f64; 4],
}

#[derive(Deserialize)]
struct SampleDataRec {
    token: String,
    sample_token: String,
    filename: String,
    is_key_frame: bool,
    calibrated_sensor_token: String,
    ego_pose_token: String,
}

#[derive(Deserialize)]
struct CategoryRec {
    token: String,
    name: String,
}

#[derive(Deserialize)]
struct InstanceRec {
    token: String,
    category_token: String,
    first_annotation_token: String,
}

/// One `sample_annotation` record (global box).
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Annotation {
    /// Its token.
    pub token: String,
    /// The sample it belongs to.
    pub sample_token: String,
    /// Global box center.
    pub translation: [f64; 3],
    /// (w, l, h).
    pub size: [f64; 3],
    /// Global orientation (w, x, y, z).
    pub rotation: [f64; 4],
    /// LiDAR points in the box, as stored.
    pub num_lidar_pts: i64,
    /// Next annotation of the instance, "" at the end.
    pub next: String,
}

/// An instance in file order: its token, category name and first annotation.
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceEntry {
    /// Instance token.
    pub token: String,
    /// Devkit category name, e.g. `vehicle.car`.
    pub category_name: String,
    /// Token of its first annotation.
    pub first_annotation_token: String,
}

/// A sample's LIDAR_TOP key frame.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarFrame {
    /// Path relative to the dataroot.
    pub filename: String,
    /// calibrated_sensor: sensor → ego.
    pub sensor_to_ego: Pose,
    /// ego_pose: ego → global.
    pub ego_to_global: Pose,
}

/// Every table the reader needs, cross-checked: each token reference
/// resolves, each pose is a rotation.
#[derive(Clone, Debug, Default)]
pub struct NuScenesIndex {
    /// Instances in file order.
    pub instances: Vec<InstanceEntry>,
    /// sample_annotation by token.
    pub annotations: HashMap<String, Annotation>,
    /// sample token → scene name.
    pub sample_scene: HashMap<String, String>,
    /// sample token → its LIDAR_TOP key frame.
    pub lidar: HashMap<String, LidarFrame>,
}

/// Checks that `token` is a key of `map`.
fn resolve<'m, V>(
    map: &'m HashMap<String, V>,
    table: &'static str,
    record: &str,
    field: &'static str,
    token: &str,
    target: &'static str,
) -> Result<&'m V, DataError> {
    map.get(token).ok_or_else(|| DataError::DanglingToken {
        table,
        record: record.to_string(),
        field,
        token: token.to_string(),
        target,
    })
}

/// Parses one table (a JSON array of records); `path` names it in errors.
fn parse_table<T: DeserializeOwned>(bytes: &[u8], path: &Path) -> Result<Vec<T>, DataError> {
    serde_json::from_slice(bytes).map_err(|source| DataError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Indexes records by token, rejecting duplicates.
fn by_token<T>(
    records: Vec<T>,
    table: &str,
    token: impl Fn(&T) -> &str,
) -> Result<HashMap<String, T>, DataError> {
    let mut map = HashMap::with_capacity(records.len());
    for r in records {
        let t = token(&r).to_string();
        if map.contains_key(&t) {
            return Err(DataError::BadRecord {
                table: table.to_string(),
                record: t,
                message: "duplicate token".to_string(),
            });
        }
        map.insert(t, r);
    }
    Ok(map)
}

/// A pose record, or a `BadRecord` naming it.
fn pose(table: &str, token: &str, t: [f64; 3], q: [f64; 4]) -> Result<Pose, DataError> {
    Pose::from_wxyz(t, q).map_err(|e| DataError::BadRecord {
        table: table.to_string(),
        record: token.to_string(),
        message: e.to_string(),
    })
}

impl NuScenesIndex {
    /// Reads and indexes the tables under `table_dir`
    /// (`<dataroot>/<version>/`), each file read and parsed exactly once.
    pub fn load(table_dir: &Path) -> Result<Self, DataError> {
        let files: Vec<(PathBuf, Vec<u8>)> = TABLES
            .iter()
            .map(|t| {
                let path = table_dir.join(format!("{t}.json"));
                let bytes = std::fs::read(&path).map_err(|e| DataError::io(&path, e))?;
                Ok((path, bytes))
            })
            .collect::<Result<_, DataError>>()?;
        Self::from_tables(std::array::from_fn(|i| {
            (files[i].0.as_path(), files[i].1.as_slice())
        }))
    }

    /// Indexes the tables from their bytes: `tables[i]` holds the path (for
    /// errors) and content of [`TABLES`]`[i]`. This is the fuzzing entry.
    pub fn from_tables(tables: [(&Path, &[u8]); 9]) -> Result<Self, DataError> {
        let parse_at = |i: usize| tables[i];
        let (p, b) = parse_at(0);
        let scenes = by_token(parse_table::<SceneRec>(b, p)?, "scene", |r| &r.token)?;
        let (p, b) = parse_at(1);
        let samples = parse_table::<SampleRec>(b, p)?;
        let (p, b) = parse_at(2);
        let sensors = by_token(parse_table::<SensorRec>(b, p)?, "sensor", |r| &r.token)?;
        let (p, b) = parse_at(3);
        let calibs = by_token(
            parse_table::<CalibratedSensorRec>(b, p)?,
            "calibrated_sensor",
            |r| &r.token,
        )?;
        let (p, b) = parse_at(4);
        let egos = by_token(parse_table::<EgoPoseRec>(b, p)?, "ego_pose", |r| &r.token)?;
        let (p, b) = parse_at(5);
        let sample_data = parse_table::<SampleDataRec>(b, p)?;
        let (p, b) = parse_at(6);
        let categories = by_token(parse_table::<CategoryRec>(b, p)?, "category", |r| &r.token)?;
        let (p, b) = parse_at(7);
        let instances = parse_table::<InstanceRec>(b, p)?;
        let (p, b) = parse_at(8);
        let annotations = by_token(parse_table::<Annotation>(b, p)?, "sample_annotation", |r| {
            &r.token
        })?;

        let mut sample_scene = HashMap::with_capacity(samples.len());
        for s in &samples {
            let scene = resolve(
                &scenes,
                "sample",
                &s.token,
                "scene_token",
                &s.scene_token,
                "scene",
            )?;
            if sample_scene
                .insert(s.token.clone(), scene.name.clone())
                .is_some()
            {
                return Err(DataError::BadRecord {
                    table: "sample".to_string(),
                    record: s.token.clone(),
                    message: "duplicate token".to_string(),
                });
            }
        }

        let mut lidar = HashMap::new();
        for sd in &sample_data {
            let cs = resolve(
                &calibs,
                "sample_data",
                &sd.token,
                "calibrated_sensor_token",
                &sd.calibrated_sensor_token,
                "calibrated_sensor",
            )?;
            let ego = resolve(
                &egos,
                "sample_data",
                &sd.token,
                "ego_pose_token",
                &sd.ego_pose_token,
                "ego_pose",
            )?;
            let sensor = resolve(
                &sensors,
                "calibrated_sensor",
                &cs.token,
                "sensor_token",
                &cs.sensor_token,
                "sensor",
            )?;
            if !sd.is_key_frame || sensor.channel != LIDAR_CHANNEL {
                continue;
            }
            resolve(
                &sample_scene,
                "sample_data",
                &sd.token,
                "sample_token",
                &sd.sample_token,
                "sample",
            )?;
            let frame = LidarFrame {
                filename: sd.filename.clone(),
                sensor_to_ego: pose("calibrated_sensor", &cs.token, cs.translation, cs.rotation)?,
                ego_to_global: pose("ego_pose", &ego.token, ego.translation, ego.rotation)?,
            };
            if lidar.insert(sd.sample_token.clone(), frame).is_some() {
                return Err(DataError::BadRecord {
                    table: "sample_data".to_string(),
                    record: sd.token.clone(),
                    message: format!(
                        "second {LIDAR_CHANNEL} key frame of sample {}",
                        sd.sample_token
                    ),
                });
            }
        }

        for a in annotations.values() {
            resolve(
                &sample_scene,
                "sample_annotation",
                &a.token,
                "sample_token",
                &a.sample_token,
                "sample",
            )?;
            if !a.next.is_empty() {
                resolve(
                    &annotations,
                    "sample_annotation",
                    &a.token,
                    "next",
                    &a.next,
                    "sample_annotation",
                )?;
            }
        }

        let instances = instances
            .into_iter()
            .map(|i| {
                let cat = resolve(
                    &categories,
                    "instance",
                    &i.token,
                    "category_token",
                    &i.category_token,
                    "category",
                )?;
                resolve(
                    &annotations,
                    "instance",
                    &i.token,
                    "first_annotation_token",
                    &i.first_annotation_token,
                    "sample_annotation",
                )?;
                Ok(InstanceEntry {
                    token: i.token,
                    category_name: cat.name.clone(),
                    first_annotation_token: i.first_annotation_token,
                })
            })
            .collect::<Result<_, DataError>>()?;

        Ok(Self {
            instances,
            annotations,
            sample_scene,
            lidar,
        })
    }
}
