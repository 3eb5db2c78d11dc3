"""Training data: nuScenes / KITTI-tracking tracklets and the TrajTrack training sampler.

- `load_nuscenes` reads the directory that `trajtrack simulate --preset
  nuscenes` (or the real nuScenes) writes: the `v1.0-trainval` JSON tables
  and the `samples/LIDAR_TOP/*.pcd.bin` key frames (docs/data-and-metrics.md
  §3). Tracklets follow docs/data-and-metrics.md §3.5: instances in file order, the `next` chain of
  annotations, one frame per annotation, clouds in the global frame.
- `load_kitti` reads KITTI tracking (`training/label_02`, `calib`,
  `velodyne`, docs/data-and-metrics.md §4), as `trajtrack simulate --preset kitti` writes it.
- `TrainSampler` is `TrainSamplerTraj` (docs/data-and-metrics.md §6): reference-box noise, search-box
  offsets, flip, at least `search_thr + 1` search points, the crop of
  docs/stage1.md §2.2, and the IMM history/future window of the Rust
  `ImmConfig::window` (online: the history ends before frame t, future index
  `future_index` is frame t).

Every cloud is parsed once and kept in memory (float32, global frame),
grouped by ground cells (`CellCloud`), so that a crop transforms only the
points under its window instead of the whole sweep.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .imm import METRES_PER_IMM_UNIT
from .stage1 import crop_in_range

#: Side of the ground cells (m) that `CellCloud` groups a sweep's points by.
CELL_M = 4.0

#: nuScenes category names per tracking class (docs/data-and-metrics.md §3.4).
CATEGORIES = {
    "car": ["vehicle.car"],
    "pedestrian": ["human.pedestrian.adult", "human.pedestrian.child",
                   "human.pedestrian.construction_worker", "human.pedestrian.police_officer"],
    "truck": ["vehicle.truck"],
    "trailer": ["vehicle.trailer"],
    "bus": ["vehicle.bus.bendy", "vehicle.bus.rigid"],
}


class DataError(ValueError):
    """Malformed dataset input, with the file or record it came from."""


def quat_to_matrix(q) -> np.ndarray:
    """3×3 rotation of a (w, x, y, z) quaternion, normalised first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quat_yaw(q) -> float:
    """pyquaternion yaw: atan2(2(wz − xy), 1 − 2(y² + z²)) (docs/data-and-metrics.md §1.2)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return math.atan2(2 * (w * z - x * y), 1 - 2 * (y * y + z * z))


@dataclass
class Box:
    """A yaw-only box: centre (3,), size (w, l, h), yaw (rad)."""
    center: np.ndarray
    wlh: np.ndarray
    yaw: float

    def offset(self, dx: float, dy: float, dz: float, dtheta_deg: float = 0.0) -> "Box":
        """`getOffsetBB`: c + R·(dx, dy, dz), yaw + dθ, same size."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        center = self.center + np.array([c * dx - s * dy, s * dx + c * dy, dz])
        return Box(center, self.wlh.copy(), self.yaw + math.radians(dtheta_deg))

    def to_local(self, point: np.ndarray) -> np.ndarray:
        """Rᵀ(p − c) for a 3-vector."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = point - self.center
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


@dataclass
class Tracklet:
    """One instance's annotated frames: boxes and the index of each frame's cloud."""
    token: str
    boxes: List[Box]
    clouds: List[int]


class CellCloud:
    """A cloud's points grouped by `CELL_M` × `CELL_M` ground cells.

    `near` returns, in their original order, the points of every cell that
    meets a square around a centre: a superset of any window that fits in
    the square, so a crop of `near`'s points equals the crop of the whole
    cloud, row for row (`crop_window`)."""

    def __init__(self, points: np.ndarray):
        cells = np.floor(points[:, :2].astype(np.float64) / CELL_M).astype(np.int64)
        self.lo = cells.min(0) if len(cells) else np.zeros(2, np.int64)
        cells -= self.lo
        self.rows = int(cells[:, 1].max()) + 1 if len(cells) else 1
        key = cells[:, 0] * self.rows + cells[:, 1]
        order = np.argsort(key, kind="stable")
        self.points = points[order]
        self.original = order.astype(np.int32)  # each sorted point's row in the original cloud
        self.keys, self.starts = np.unique(key[order], return_index=True)
        self.starts = np.append(self.starts, len(order))

    def all(self) -> np.ndarray:
        """Every point, in the original order."""
        out = np.empty_like(self.points)
        out[self.original] = self.points
        return out

    def near(self, center, half: float) -> np.ndarray:
        """The points of the cells that meet the square of half side `half`
        (m) around `center`'s xy, in their original order."""
        x0, y0 = (math.floor((center[k] - half) / CELL_M) - int(self.lo[k]) for k in (0, 1))
        x1, y1 = (math.floor((center[k] + half) / CELL_M) - int(self.lo[k]) for k in (0, 1))
        y0, y1 = max(y0, 0), min(y1, self.rows - 1)
        spans = []
        if y0 <= y1:
            for x in range(max(x0, 0), x1 + 1):
                a, b = np.searchsorted(self.keys, [x * self.rows + y0, x * self.rows + y1 + 1])
                if a < b:
                    spans.append(np.arange(self.starts[a], self.starts[b]))
        if not spans:
            return self.points[:0]
        rows = np.concatenate(spans)
        return self.points[rows[np.argsort(self.original[rows], kind="stable")]]


def window_half_extent(point_range) -> float:
    """Half side of the ground square around a box centre that holds the
    box-frame window `point_range` at any yaw (its farthest corner), plus
    1 cm for the float32 rounding of the crop's transform."""
    x = max(abs(point_range[0]), abs(point_range[3]))
    y = max(abs(point_range[1]), abs(point_range[4]))
    return math.hypot(x, y) + 0.01


def crop_window(cloud: CellCloud, center, yaw: float, point_range) -> np.ndarray:
    """`crop_in_range` of the whole cloud, reading only the cells under the window."""
    return crop_in_range(cloud.near(center, window_half_extent(point_range)), center, yaw, point_range)


class CloudStore:
    """Point clouds (x, y, z, intensity) parsed on first use and kept as
    `CellCloud`s: nuScenes LIDAR_TOP key frames moved to the global frame,
    KITTI velodyne scans as they are."""

    def __init__(self, root: Path):
        self.root = root
        self.entries: List[tuple] = []  # (filename, columns, R_cs, t_cs, R_ego, t_ego)
        self.cache: Dict[int, CellCloud] = {}
        self.velodyne: Dict[str, int] = {}  # KITTI scan file → its entry

    def add(self, filename: str, cs: dict, ego: dict) -> int:
        """A nuScenes `.pcd.bin` (5 columns) with its sensor→ego→global poses."""
        self.entries.append((filename, 5, quat_to_matrix(cs["rotation"]), np.asarray(cs["translation"], np.float64),
                             quat_to_matrix(ego["rotation"]), np.asarray(ego["translation"], np.float64)))
        return len(self.entries) - 1

    def add_velodyne(self, filename: str) -> int:
        """A KITTI velodyne `.bin` (4 columns), kept in its own frame: one
        entry per scan, however many tracklets see it."""
        index = self.velodyne.get(filename)
        if index is None:
            eye, zero = np.eye(3), np.zeros(3)
            self.entries.append((filename, 4, eye, zero, eye, zero))
            index = self.velodyne[filename] = len(self.entries) - 1
        return index

    def cell_cloud(self, index: int) -> CellCloud:
        """Cloud `index`, read on first use."""
        cloud = self.cache.get(index)
        if cloud is None:
            cloud = CellCloud(self._read(index))
            self.cache[index] = cloud
        return cloud

    def get(self, index: int) -> np.ndarray:
        """Cloud `index`'s points (N×4), in file order."""
        return self.cell_cloud(index).all()

    def _read(self, index: int) -> np.ndarray:
        filename, columns, r_cs, t_cs, r_ego, t_ego = self.entries[index]
        path = self.root / filename
        if columns == 4 and not path.exists():
            return np.zeros((1, 4), np.float32)  # KITTI's missing scans: one zero point (docs/data-and-metrics.md §4.2)
        raw = np.fromfile(path, dtype="<f4")
        if raw.size % columns:
            raise DataError(f"{path}: {raw.size} float32 values, not a multiple of {columns}")
        raw = raw.reshape(-1, columns)
        if not np.all(np.isfinite(raw[:, :4])):
            raise DataError(f"{path}: non-finite point values")
        # As the devkit's LidarPointCloud (and the tracker's reader,
        # `PointCloud::transform`): each rotation in f64 rounded to f32, each
        # translation cast to f32 and added in f32.
        xyz = raw[:, :3].astype(np.float32)
        for rot, trans in ((r_cs, t_cs), (r_ego, t_ego)):
            xyz = (xyz.astype(np.float64) @ rot.T).astype(np.float32) + trans.astype(np.float32)
        return np.concatenate([xyz, raw[:, 3:4].astype(np.float32)], axis=1)


def _table(version_dir: Path, name: str) -> list:
    path = version_dir / f"{name}.json"
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"{path}: {e}") from e
    if not isinstance(data, list):
        raise DataError(f"{path}: not a JSON array")
    return data


def split_scene_names(root: Path, split: str) -> Optional[set]:
    """Scene names of `split` ("train" or "val") from the simulator's
    `trajtrack-sim.json`; None (all scenes) for a dataset without it."""
    meta = root / "trajtrack-sim.json"
    if not meta.exists():
        return None
    with open(meta) as f:
        splits = json.load(f)["splits"]
    if split not in splits:
        raise DataError(f"{meta}: no split {split!r}")
    return set(splits[split]["scenes"])


def load_nuscenes(root, category: str, split: str = "train", version: str = "v1.0-trainval",
                  min_points: int = 0):
    """Tracklets of `category` in `split` (docs/data-and-metrics.md §3.5) and their cloud store."""
    root = Path(root)
    vdir = root / version
    if category not in CATEGORIES:
        raise DataError(f"unknown category {category!r}")
    names = set(CATEGORIES[category])
    cats = {c["token"]: c["name"] for c in _table(vdir, "category")}
    scenes = {s["token"]: s["name"] for s in _table(vdir, "scene")}
    sample_scene = {s["token"]: scenes[s["scene_token"]] for s in _table(vdir, "sample")}
    sensors = {s["token"]: s["channel"] for s in _table(vdir, "sensor")}
    cs = {c["token"]: c for c in _table(vdir, "calibrated_sensor")}
    ego = {e["token"]: e for e in _table(vdir, "ego_pose")}
    store = CloudStore(root)
    lidar: Dict[str, int] = {}
    for sd in _table(vdir, "sample_data"):
        calib = cs.get(sd["calibrated_sensor_token"])
        if calib is None:
            raise DataError(f"sample_data {sd['token']}: unknown calibrated_sensor")
        if sd["is_key_frame"] and sensors.get(calib["sensor_token"]) == "LIDAR_TOP":
            lidar[sd["sample_token"]] = store.add(sd["filename"], calib, ego[sd["ego_pose_token"]])
    anns = {a["token"]: a for a in _table(vdir, "sample_annotation")}
    wanted = split_scene_names(root, split)
    tracklets = []
    for inst in _table(vdir, "instance"):
        if cats.get(inst["category_token"]) not in names:
            continue
        first = anns[inst["first_annotation_token"]]
        if wanted is not None and sample_scene[first["sample_token"]] not in wanted:
            continue
        if first["num_lidar_pts"] < min_points:
            continue
        boxes, clouds, ann = [], [], first
        while True:
            if ann["sample_token"] not in lidar:
                raise DataError(f"sample {ann['sample_token']}: no LIDAR_TOP key frame")
            boxes.append(Box(np.asarray(ann["translation"], np.float64), np.asarray(ann["size"], np.float64),
                             quat_yaw(ann["rotation"])))
            clouds.append(lidar[ann["sample_token"]])
            if not ann["next"]:
                break
            if len(boxes) > len(anns):
                raise DataError(f"sample_annotation {first['token']}: the `next` chain loops")
            ann = anns[ann["next"]]
        tracklets.append(Tracklet(inst["token"], boxes, clouds))
    return tracklets, store


#: KITTI label types per tracking class (docs/data-and-metrics.md §4.4).
KITTI_TYPES = {"car": "Car", "pedestrian": "Pedestrian", "van": "Van", "cyclist": "Cyclist"}


def kitti_box(h: float, w: float, l: float, x: float, y: float, z: float, ry: float, tr_velo_cam: np.ndarray) -> Box:
    """A label_02 box (camera frame, bottom centre) in the velodyne frame
    (docs/data-and-metrics.md §4.2): centre T⁻¹·(x, y − h/2, z), yaw −(ry + π/2), wlh (w, l, h)."""
    t = np.vstack([tr_velo_cam, [0.0, 0.0, 0.0, 1.0]])
    c = np.linalg.inv(t) @ np.array([x, y - h / 2, z, 1.0])
    yaw = -(ry + math.pi / 2)
    return Box(c[:3], np.array([w, l, h]), math.atan2(math.sin(yaw), math.cos(yaw)))


def _kitti_calib(path: Path) -> np.ndarray:
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise DataError(f"{path}: {e}") from e
    for n, line in enumerate(lines, 1):
        key, _, rest = line.partition(" ")
        if key.rstrip(":") == "Tr_velo_cam":
            try:
                return np.array([float(v) for v in rest.split()], np.float64).reshape(3, 4)
            except ValueError as e:
                raise DataError(f"{path}:{n}: bad Tr_velo_cam: {e}") from e
    raise DataError(f"{path}: no Tr_velo_cam")


def load_kitti(root, category: str, split: str = "train"):
    """KITTI-tracking tracklets (docs/data-and-metrics.md §4.4) under `root/training`, and their
    cloud store. Sequences: the split's scenes of `trajtrack-sim.json`, else
    all. Boxes and points stay in each frame's velodyne frame (no ego-motion
    compensation, as the reference loader)."""
    root = Path(root)
    if category not in KITTI_TYPES:
        raise DataError(f"unknown KITTI category {category!r}")
    wanted = split_scene_names(root, split)
    label_dir = root / "training" / "label_02"
    if not label_dir.is_dir():
        raise DataError(f"{label_dir}: not a directory")
    store = CloudStore(root)
    tracklets = []
    for label_path in sorted(label_dir.glob("*.txt")):
        seq = label_path.stem
        if wanted is not None and seq not in wanted:
            continue
        calib = _kitti_calib(root / "training" / "calib" / f"{seq}.txt")
        tracks: Dict[int, list] = {}
        for n, line in enumerate(label_path.read_text().splitlines(), 1):
            f = line.split()
            if not f:
                continue
            if len(f) < 17:
                raise DataError(f"{label_path}:{n}: {len(f)} columns, expected 17")
            if f[2] != KITTI_TYPES[category]:
                continue
            try:
                frame, tid = int(f[0]), int(f[1])
                h, w, l, x, y, z, ry = (float(v) for v in f[10:17])
            except ValueError as e:
                raise DataError(f"{label_path}:{n}: {e}") from e
            tracks.setdefault(tid, []).append((frame, kitti_box(h, w, l, x, y, z, ry, calib)))
        for tid, rows in tracks.items():  # dicts keep first-appearance order
            rows.sort(key=lambda r: r[0])
            clouds = [store.add_velodyne(f"training/velodyne/{seq}/{fr:06d}.bin") for fr, _ in rows]
            tracklets.append(Tracklet(f"{seq}:{tid}", [b for _, b in rows], clouds))
    return tracklets, store


def load_dataset(root, category: str, split: str = "train"):
    """nuScenes or KITTI tracking, detected from the layout."""
    if (Path(root) / "training" / "label_02").is_dir():
        return load_kitti(root, category, split)
    return load_nuscenes(root, category, split)


class PooledStore:
    """Several datasets' cloud stores behind one index space."""

    def __init__(self, stores: List[CloudStore]):
        self.stores = stores
        self.offsets = np.cumsum([0] + [len(s.entries) for s in stores])

    def cell_cloud(self, index: int) -> CellCloud:
        """Cloud `index` of the pooled index space."""
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return self.stores[k].cell_cloud(index - int(self.offsets[k]))

    def get(self, index: int) -> np.ndarray:
        """Cloud `index`'s points (N×4), in file order."""
        return self.cell_cloud(index).all()


def pool_datasets(datasets):
    """(tracklets, store) pairs of several roots → one list of tracklets over a
    `PooledStore` (one dataset is returned as it is)."""
    if len(datasets) == 1:
        return datasets[0]
    store = PooledStore([s for _, s in datasets])
    tracklets = [Tracklet(t.token, t.boxes, [c + int(off) for c in t.clouds])
                 for (ts, _), off in zip(datasets, store.offsets) for t in ts]
    return tracklets, store


def imm_window(frame: int, history_len: int, current_future_index: int):
    """The Rust `ImmConfig::window` (frame ≥ 1): (history frames, future index).
    Frame 0 uses frame 1's window."""
    frame = max(frame, 1)
    future_index = 0 if frame < history_len else min(frame - history_len, current_future_index)
    newest = frame - 1 - future_index
    frames = [max(newest + i + 1 - history_len, 0) for i in range(history_len)]
    return frames, future_index


class TrainSampler:
    """TrajTrack's `TrainSamplerTraj` (docs/data-and-metrics.md §6).

    Index i → tracklet frame a = i // num_candidates, candidate i % num_candidates.
    A sample is a dict of numpy arrays: prev_points, this_points (N×4, box frame),
    wlh (3,), box_label (3,), and the IMM target: history [H,2], future [T,2]
    (IMM units, global), future_mask [T], heading (rad), future_index.
    """

    def __init__(self, tracklets: List[Tracklet], store: CloudStore, point_range, *,
                 history_len: int = 4, horizon: int = 12, current_future_index: int = 3,
                 num_candidates: int = 4, search_thr: int = 5, flip: bool = True, reverse: float = 0.0,
                 seed: int = 0):
        self.tracklets = [t for t in tracklets if t.boxes]
        self.store = store
        self.range = list(point_range)
        self.history_len, self.horizon = history_len, horizon
        self.current_future_index = current_future_index
        self.num_candidates, self.search_thr, self.flip = num_candidates, search_thr, flip
        self.reverse = reverse
        lengths = np.array([len(t.boxes) for t in self.tracklets], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(lengths)])
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return int(self.starts[-1]) * self.num_candidates

    def locate(self, index: int):
        a = index // self.num_candidates
        k = int(np.searchsorted(self.starts, a, side="right") - 1)
        return self.tracklets[k], a - int(self.starts[k]), index % self.num_candidates

    def __getitem__(self, index: int) -> dict:
        for _ in range(100):
            sample = self.try_sample(index)
            if sample is not None:
                return sample
            index = int(self.rng.integers(len(self)))
        raise DataError("no sample with enough search points in 100 draws")

    def try_sample(self, index: int) -> Optional[dict]:
        tr, this, cand = self.locate(index)
        prev = max(this - 1, 0)
        rng = self.rng
        # Time reversal (`reverse`, not in the released sampler): the pair
        # runs backwards, frame t as "previous" and t − 1 as "current", so
        # motion along the heading is as often backwards as forwards. No
        # draw when it is off, so the released stream of samples is kept.
        src, dst = prev, this
        if self.reverse > 0 and this > 0 and rng.random() < self.reverse:
            src, dst = this, prev
        prev_gt, this_gt = tr.boxes[src], tr.boxes[dst]
        if cand == 0:
            ref = prev_gt
            base = ref
        else:
            o = rng.uniform(-0.3, 0.3, 4)
            ref = prev_gt.offset(o[0], o[1], o[2], 5.0 * o[3])
            n = rng.standard_normal(3)
            base = ref.offset(0.3 * n[0], 0.1 * n[1], 0.1 * n[2], 0.0)
        this_pts = crop_window(self.store.cell_cloud(tr.clouds[dst]), base.center, base.yaw, self.range)
        if not self._count(this_pts) > self.search_thr:
            return None
        prev_pts = crop_window(self.store.cell_cloud(tr.clouds[src]), ref.center, ref.yaw, self.range)
        label = base.to_local(this_gt.center)
        if self.flip and rng.random() < 0.5:
            prev_pts = prev_pts * np.array([1, -1, 1, 1], np.float32)
            this_pts = this_pts * np.array([1, -1, 1, 1], np.float32)
            label = label * np.array([1.0, -1.0, 1.0])
        sample = {"prev_points": prev_pts, "this_points": this_pts,
                  "wlh": ref.wlh.astype(np.float32), "box_label": label.astype(np.float32)}
        sample.update(self.trajectory(tr, this))
        return sample

    def draw_weights(self, moving_weight: float, threshold: float = 0.5) -> np.ndarray:
        """A draw weight per sampler index (not in the released sampler):
        `moving_weight` where the ground-truth centre moved more than
        `threshold` m in xy from the previous frame to this one, else 1.

        Parked and slow pairs are most of a nuScenes car split; weighting
        the moving pairs gives them more of the gradient."""
        steps = []
        for tr in self.tracklets:
            xy = np.array([b.center[:2] for b in tr.boxes], np.float64)
            steps.append(np.r_[0.0, np.linalg.norm(np.diff(xy, axis=0), axis=1)])
        weight = np.where(np.concatenate(steps) > threshold, moving_weight, 1.0)
        return np.repeat(weight, self.num_candidates)

    @staticmethod
    def _count(points: np.ndarray) -> int:
        """Points in a crop, not counting the empty-crop sentinel."""
        return 0 if len(points) == 1 and not points.any() else len(points)

    def trajectory(self, tr: Tracklet, this: int) -> dict:
        """`trajectory_window` of the tracklet's GT boxes for frame `this`."""
        return trajectory_window(tr.boxes, this, self.history_len, self.horizon, self.current_future_index)


def trajectory_window(boxes: List[Box], this: int, history_len: int, horizon: int,
                      current_future_index: int) -> dict:
    """The IMM's training window for frame `this`: the history of
    `imm_window` (ending before `this`, front-padded with frame 0) and the
    `horizon` frames after it; frames past the end repeat the last one with
    mask 0. Positions are box centres xy / 10; the heading is the yaw of the
    newest history frame (the tracker's box at t−1)."""
    frames, future_index = imm_window(this, history_len, current_future_index)
    xy = lambda i: boxes[min(i, len(boxes) - 1)].center[:2] / METRES_PER_IMM_UNIT
    future = [frames[-1] + 1 + j for j in range(horizon)]
    return {
        "history": np.stack([xy(i) for i in frames]).astype(np.float32),
        "future": np.stack([xy(i) for i in future]).astype(np.float32),
        "future_mask": np.array([i < len(boxes) for i in future], np.float32),
        "heading": np.float32(boxes[frames[-1]].yaw),
        "future_index": future_index,
    }
