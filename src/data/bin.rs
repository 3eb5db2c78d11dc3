//! Little-endian f32 point files: KITTI `.bin` (4 values a point) and
//! nuScenes `.pcd.bin` (5 values a point, the 5th — ring index — dropped).

use std::io::Read;
use std::path::Path;

use super::DataError;
use crate::geometry::PointCloud;

/// Values per point in a KITTI velodyne `.bin`: x, y, z, reflectance.
pub const KITTI_VALUES_PER_POINT: usize = 4;
/// Values per point in a nuScenes `.pcd.bin`: x, y, z, intensity, ring.
pub const NUSCENES_VALUES_PER_POINT: usize = 5;

/// Parses the bytes of a point file with `values_per_point` f32 values a
/// point, keeping the first four. Non-finite points are dropped and counted.
/// `path` only names the file in errors.
pub fn parse_point_bin(
    bytes: &[u8],
    values_per_point: usize,
    path: &Path,
) -> Result<PointCloud, DataError> {
    let record = 4 * values_per_point;
    if values_per_point < 4 || !bytes.len().is_multiple_of(record) {
        return Err(DataError::BinSize {
            path: path.to_path_buf(),
            len: bytes.len(),
            record,
        });
    }
    Ok(PointCloud::from_le_records(bytes, values_per_point))
}

/// Reads a point file (see [`parse_point_bin`]). A KITTI file is read
/// straight into the point buffer, with no intermediate byte copy.
pub fn read_point_bin(path: &Path, values_per_point: usize) -> Result<PointCloud, DataError> {
    if values_per_point != KITTI_VALUES_PER_POINT || cfg!(target_endian = "big") {
        let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
        return parse_point_bin(&bytes, values_per_point, path);
    }
    let mut file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let len = file.metadata().map_err(|e| DataError::io(path, e))?.len() as usize;
    let record = 4 * KITTI_VALUES_PER_POINT;
    if !len.is_multiple_of(record) {
        return Err(DataError::BinSize {
            path: path.to_path_buf(),
            len,
            record,
        });
    }
    let mut points = vec![[0f32; 4]; len / record];
    file.read_exact(bytemuck::cast_slice_mut(&mut points))
        .map_err(|e| DataError::io(path, e))?;
    Ok(PointCloud::from_points(points))
}

/// Encodes a cloud as `values_per_point` (≥ 4) little-endian f32 values a
/// point; values past the fourth are written as 0.
pub fn encode_point_bin(cloud: &PointCloud, values_per_point: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(cloud.len() * 4 * values_per_point);
    for p in cloud.points() {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for _ in 4..values_per_point {
            out.extend_from_slice(&0f32.to_le_bytes());
        }
    }
    out
}

/// Writes a point file (see [`encode_point_bin`]), creating parent folders.
pub fn write_point_bin(
    path: &Path,
    cloud: &PointCloud,
    values_per_point: usize,
) -> Result<(), DataError> {
    write_file(path, &encode_point_bin(cloud, values_per_point))
}

/// Writes `bytes` to `path`, creating its parent folders.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
    }
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}
