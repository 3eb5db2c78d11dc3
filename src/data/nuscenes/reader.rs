//! Reading nuScenes tracklets in the global frame (docs/data-and-metrics.md §3).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::splits::split_scenes;
use super::tables::{Annotation, NuScenesIndex};
use crate::data::{Category, CloudSource, DataError, Frame, FrameMeta, Tracklet};
use crate::geometry::Box3;

/// A nuScenes dataset: its dataroot and its tables, parsed once at
/// [`NuScenes::open`] and shared by every [`NuScenes::tracklets`] call.
#[derive(Clone, Debug)]
pub struct NuScenes {
    root: PathBuf,
    index: NuScenesIndex,
}

impl NuScenes {
    /// Opens `<root>/<version>/` (e.g. version `v1.0-trainval`), reading
    /// and cross-checking each table once.
    pub fn open(root: impl Into<PathBuf>, version: &str) -> Result<Self, DataError> {
        let root = root.into();
        let index = NuScenesIndex::load(&root.join(version))?;
        Ok(Self { root, index })
    }

    /// The indexed tables.
    pub fn index(&self) -> &NuScenesIndex {
        &self.index
    }

    /// The dataroot.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The tracklets of `category` in `split` (docs/data-and-metrics.md §3.5): instances in
    /// file order whose first annotation's scene is in the split, whose
    /// category maps to `category`, and whose first annotation has
    /// `num_lidar_pts ≥ min_points` (see
    /// [`super::trajtrack_min_points`]); each follows `next` to the end, one
    /// frame per annotation, nothing else filtered. With
    /// `preload_offset = Some(o)` every cloud is cropped to the GT box ±o m
    /// (TrajTrack uses 10 even at test, **QUIRK**; Open3DSOT `None`).
    pub fn tracklets(
        &self,
        split: &str,
        category: Category,
        min_points: i64,
        preload_offset: Option<f64>,
    ) -> Result<Vec<Tracklet>, DataError> {
        let scenes: HashSet<&str> = split_scenes(split)?.iter().copied().collect();
        let names = category.nuscenes_names();
        let mut out = Vec::new();
        for inst in &self.index.instances {
            if !names.contains(&inst.category_name.as_str()) {
                continue;
            }
            let first = &self.index.annotations[&inst.first_annotation_token];
            let scene = &self.index.sample_scene[&first.sample_token];
            if !scenes.contains(scene.as_str()) || first.num_lidar_pts < min_points {
                continue;
            }
            let frames = self
                .chain(first)?
                .into_iter()
                .enumerate()
                .map(|(i, ann)| self.frame(ann, scene, i, preload_offset))
                .collect::<Result<_, _>>()?;
            out.push(Tracklet {
                id: inst.token.clone(),
                category,
                frames,
            });
        }
        Ok(out)
    }

    /// The annotations from `first` along `next` until "".
    fn chain<'a>(&'a self, first: &'a Annotation) -> Result<Vec<&'a Annotation>, DataError> {
        let mut chain = vec![first];
        let mut cur = first;
        while !cur.next.is_empty() {
            if chain.len() > self.index.annotations.len() {
                return Err(DataError::BadRecord {
                    table: "sample_annotation".to_string(),
                    record: first.token.clone(),
                    message: "the `next` chain loops".to_string(),
                });
            }
            cur = &self.index.annotations[&cur.next];
            chain.push(cur);
        }
        Ok(chain)
    }

    /// One tracklet frame: the annotation's global box and its sample's
    /// LIDAR_TOP key frame.
    fn frame(
        &self,
        ann: &Annotation,
        scene: &str,
        frame_index: usize,
        preload_offset: Option<f64>,
    ) -> Result<Frame, DataError> {
        let location = || format!("sample_annotation record {}", ann.token);
        let gt = Box3::from_quaternion(
            DVec3::from_array(ann.translation),
            DVec3::from_array(ann.size),
            ann.rotation,
        )
        .map_err(|source| DataError::BadBox {
            location: location(),
            source,
        })?;
        let lidar =
            self.index
                .lidar
                .get(&ann.sample_token)
                .ok_or_else(|| DataError::BadRecord {
                    table: "sample".to_string(),
                    record: ann.sample_token.clone(),
                    message: "has no LIDAR_TOP key frame in sample_data".to_string(),
                })?;
        let meta = FrameMeta {
            scene: scene.to_string(),
            frame_index,
            annotation_token: ann.token.clone(),
            num_lidar_pts: Some(ann.num_lidar_pts),
        };
        let source = CloudSource::NuscenesBin {
            path: self.root.join(&lidar.filename),
            sensor_to_ego: lidar.sensor_to_ego,
            ego_to_global: lidar.ego_to_global,
        };
        Ok(Frame::new(gt, meta, source, preload_offset))
    }
}
