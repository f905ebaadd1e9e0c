//! The in-memory dataset record: what the generator produces and the nuScenes writer stores.
//!
//! One [`SceneRecord`] is one nuScenes `scene`: a fixed camera rig (one camera per UAV, with its
//! `calibrated_sensor`), and a list of key-frame samples at 2 Hz. Each sample has, per UAV, the
//! UAV body pose (`ego_pose` of that camera's `sample_data`) and the image file; the virtual
//! `LIDAR_TOP` pose (yaw only) that defines the BEV frame; and the annotated boxes of that instant.

use crate::geometry::{Intrinsics, Pose, Vec3};
use serde::{Deserialize, Serialize};

/// Vehicle classes of bhu's scenes, with their nuScenes category names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum VehicleClass {
    /// Passenger car (`vehicle.car`).
    Car,
    /// Van / minibus (`vehicle.van`; nuScenes has no van category, the `vehicle.` prefix keeps
    /// it a BEV target).
    Van,
    /// Rigid truck (`vehicle.truck`).
    Truck,
    /// Rigid bus (`vehicle.bus.rigid`).
    Bus,
    /// Motorcycle (`vehicle.motorcycle`).
    Motorcycle,
}

impl VehicleClass {
    /// All classes, in category-table order.
    pub const ALL: [VehicleClass; 5] = [
        VehicleClass::Car,
        VehicleClass::Van,
        VehicleClass::Truck,
        VehicleClass::Bus,
        VehicleClass::Motorcycle,
    ];

    /// nuScenes category name.
    pub fn category_name(self) -> &'static str {
        match self {
            VehicleClass::Car => "vehicle.car",
            VehicleClass::Van => "vehicle.van",
            VehicleClass::Truck => "vehicle.truck",
            VehicleClass::Bus => "vehicle.bus.rigid",
            VehicleClass::Motorcycle => "vehicle.motorcycle",
        }
    }

    /// Short name for tables.
    pub fn short_name(self) -> &'static str {
        match self {
            VehicleClass::Car => "car",
            VehicleClass::Van => "van",
            VehicleClass::Truck => "truck",
            VehicleClass::Bus => "bus",
            VehicleClass::Motorcycle => "motorcycle",
        }
    }
}

/// Motion state, stored as the nuScenes attribute `vehicle.moving|stopped|parked`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum VehicleState {
    /// Driving (speed ≥ 0.5 m/s).
    Moving,
    /// Temporarily stopped on the road (queue, red light).
    Stopped,
    /// Parked (never moves in the scene).
    Parked,
}

impl VehicleState {
    /// All states, in attribute-table order.
    pub const ALL: [VehicleState; 3] = [
        VehicleState::Moving,
        VehicleState::Stopped,
        VehicleState::Parked,
    ];

    /// nuScenes attribute name.
    pub fn attribute_name(self) -> &'static str {
        match self {
            VehicleState::Moving => "vehicle.moving",
            VehicleState::Stopped => "vehicle.stopped",
            VehicleState::Parked => "vehicle.parked",
        }
    }
}

/// nuScenes visibility level (token "1"…"4") of a visible fraction f ∈ [0, 1]:
/// 1: [0, 0.4), 2: [0.4, 0.6), 3: [0.6, 0.8), 4: [0.8, 1].
pub fn visibility_level(fraction: f64) -> u8 {
    if fraction >= 0.8 {
        4
    } else if fraction >= 0.6 {
        3
    } else if fraction >= 0.4 {
        2
    } else {
        1
    }
}

/// One annotated 3D box at one sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectBox {
    /// Instance index within the scene (stable over its samples).
    pub instance: u32,
    /// Vehicle class.
    pub class: VehicleClass,
    /// Box centre in the world frame, metres (z = height / 2 for a box on the ground).
    pub center: Vec3,
    /// Size `[width, length, height]` in metres (nuScenes order).
    pub size: Vec3,
    /// Heading (rad, about +z; the box's length axis points along (cos yaw, sin yaw)).
    pub yaw: f64,
    /// Motion state.
    pub state: VehicleState,
    /// Visible fraction of the box (maximum over the UAV views), from the render.
    pub visibility: f64,
}

/// One camera of the rig (fixed over a scene): nuScenes `sensor` + `calibrated_sensor`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRig {
    /// Channel name, `UAV_1` … `UAV_n`.
    pub channel: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera → UAV body (`calibrated_sensor` translation and rotation).
    pub sensor_to_body: Pose,
}

/// One camera's data at one sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFrame {
    /// UAV body → world (this `sample_data`'s `ego_pose`).
    pub body_to_world: Pose,
    /// Image file, relative to the dataset root (`samples/UAV_k/<name>.jpg`).
    pub filename: String,
}

/// One key frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Timestamp, microseconds.
    pub timestamp_us: u64,
    /// Virtual `LIDAR_TOP` ego pose (yaw-only rotation): defines the BEV frame of this sample.
    pub lidar_pose: Pose,
    /// One entry per camera of the rig, same order.
    pub cameras: Vec<CameraFrame>,
    /// Annotated vehicles at this instant.
    pub boxes: Vec<ObjectBox>,
}

/// One scene: a rig and its samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// Unique scene name (`scene-0001`).
    pub name: String,
    /// Free-text description (generator parameters).
    pub description: String,
    /// Location / map name (`bhu-town`).
    pub location: String,
    /// Cameras, one per UAV.
    pub rigs: Vec<CameraRig>,
    /// Key frames in time order.
    pub samples: Vec<SampleRecord>,
}
