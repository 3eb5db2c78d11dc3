//! Object categories and their names in KITTI and nuScenes (docs/data-and-metrics.md §3.4, §4.4).

use super::DataError;

/// An object class a tracker can be asked to follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    /// KITTI `Car`; nuScenes `vehicle.car`.
    Car,
    /// KITTI `Pedestrian`; nuScenes `human.pedestrian.{adult, child,
    /// construction_worker, police_officer}`.
    Pedestrian,
    /// KITTI `Van` (no nuScenes class).
    Van,
    /// KITTI `Cyclist` (no nuScenes class).
    Cyclist,
    /// nuScenes `vehicle.truck`.
    Truck,
    /// nuScenes `vehicle.trailer`.
    Trailer,
    /// nuScenes `vehicle.bus.bendy`, `vehicle.bus.rigid`.
    Bus,
    /// nuScenes `vehicle.bicycle` (defined, unused by the protocol).
    Bicycle,
    /// nuScenes `vehicle.motorcycle` (defined, unused by the protocol).
    Motorcycle,
}

/// Every category, in declaration order.
const ALL: [Category; 9] = [
    Category::Car,
    Category::Pedestrian,
    Category::Van,
    Category::Cyclist,
    Category::Truck,
    Category::Trailer,
    Category::Bus,
    Category::Bicycle,
    Category::Motorcycle,
];

impl Category {
    /// The four KITTI classes that "All" stands for.
    pub const KITTI_ALL: [Category; 4] = [
        Category::Car,
        Category::Pedestrian,
        Category::Van,
        Category::Cyclist,
    ];

    /// The five nuScenes classes of the published tables.
    pub const NUSCENES_EVAL: [Category; 5] = [
        Category::Car,
        Category::Pedestrian,
        Category::Truck,
        Category::Trailer,
        Category::Bus,
    ];

    /// Parses a config name case-insensitively (`Car`, `car`, `BUS`, …).
    pub fn parse(name: &str) -> Result<Category, DataError> {
        ALL.into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(name))
            .ok_or_else(|| DataError::UnknownCategory(name.to_string()))
    }

    /// The capitalised name (`Car`), which is also the KITTI type string.
    pub fn name(&self) -> &'static str {
        match self {
            Category::Car => "Car",
            Category::Pedestrian => "Pedestrian",
            Category::Van => "Van",
            Category::Cyclist => "Cyclist",
            Category::Truck => "Truck",
            Category::Trailer => "Trailer",
            Category::Bus => "Bus",
            Category::Bicycle => "Bicycle",
            Category::Motorcycle => "Motorcycle",
        }
    }

    /// The KITTI `type` column for this class, if KITTI tracking has it.
    pub fn kitti_type(&self) -> Option<&'static str> {
        Self::KITTI_ALL.contains(self).then(|| self.name())
    }

    /// The devkit category names this class maps to (empty if none).
    pub fn nuscenes_names(&self) -> &'static [&'static str] {
        match self {
            Category::Car => &["vehicle.car"],
            Category::Pedestrian => &[
                "human.pedestrian.adult",
                "human.pedestrian.child",
                "human.pedestrian.construction_worker",
                "human.pedestrian.police_officer",
            ],
            Category::Truck => &["vehicle.truck"],
            Category::Trailer => &["vehicle.trailer"],
            Category::Bus => &["vehicle.bus.bendy", "vehicle.bus.rigid"],
            Category::Bicycle => &["vehicle.bicycle"],
            Category::Motorcycle => &["vehicle.motorcycle"],
            Category::Van | Category::Cyclist => &[],
        }
    }
}

impl std::fmt::Display for Category {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
