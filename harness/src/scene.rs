//! The run's 3-D scene, recorded with it: the robot on its tilted plane, as Foxglove's 3D
//! panel draws it. `/tf` (`foxglove.FrameTransforms`: world → plane, tilted by the plane's
//! angle, → robot, from the true pose) every [`TRANSFORM_PERIOD`] of run time, and `/scene`
//! (`foxglove.SceneUpdate`: the plane, the body and its four wheels) every [`SCENE_PERIOD`],
//! for a viewer that joins a live run late or opens the file in the middle.

use std::time::Duration;

use cmor_recorder::messages::{PLANE_FRAME, foxglove_timestamp};
use foxglove::schemas::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Pose, Quaternion, SceneEntity,
    SceneUpdate, Vector3,
};

/// The frame the plane is tilted in: z up, against gravity.
pub const WORLD_FRAME: &str = "world";
/// The robot's body frame: x forward, z out of the plane.
pub const ROBOT_FRAME: &str = "robot";

/// The body as drawn: a box on four wheels (m). The paper's CMo-R is about this size.
const BODY_SIZE_M: [f64; 3] = [0.45, 0.36, 0.12];
const WHEEL_RADIUS_M: f64 = 0.06;
const WHEEL_WIDTH_M: f64 = 0.05;
/// Half the plane's side as drawn (m).
const PLANE_HALF_SIDE_M: f64 = 3.0;
/// The robot's transform at most this often (run time): a 3-D panel needs no more.
pub const TRANSFORM_PERIOD: Duration = Duration::from_millis(20);
/// The scene again this often (run time).
pub const SCENE_PERIOD: Duration = Duration::from_secs(1);

/// When the scene's messages are due, for one run on a plane of a given tilt.
#[derive(Debug, Clone)]
pub struct Scene {
    tilt_rad: f64,
    last_transform: Option<Duration>,
    last_scene: Option<Duration>,
}

/// What the scene sends at a true pose: the transforms and the scene, where they are due.
#[derive(Debug, Default)]
pub struct SceneMessages {
    /// World → plane → robot.
    pub transforms: Option<FrameTransforms>,
    /// The plane and the robot's body.
    pub scene: Option<SceneUpdate>,
}

/// A rotation of `angle_rad` about the unit axis `(x, y, z)`.
fn rotation(axis: [f64; 3], angle_rad: f64) -> Quaternion {
    let (sin_half, cos_half) = (0.5 * angle_rad).sin_cos();
    Quaternion { x: axis[0] * sin_half, y: axis[1] * sin_half, z: axis[2] * sin_half, w: cos_half }
}

fn pose(x: f64, y: f64, z: f64, orientation: Quaternion) -> Option<Pose> {
    Some(Pose { position: Some(Vector3 { x, y, z }), orientation: Some(orientation) })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

impl Scene {
    /// A run on a plane tilted by `tilt_rad` from the horizontal (0 for a kinematic plant).
    pub fn new(tilt_rad: f64) -> Self {
        Self { tilt_rad, last_transform: None, last_scene: None }
    }

    /// The robot's true pose at `at`: what is due.
    pub fn true_pose(&mut self, at: Duration, x_m: f64, y_m: f64, heading_rad: f64) -> SceneMessages {
        let due = |last: Option<Duration>, period: Duration| last.is_none_or(|last| at >= last + period || at < last);
        let mut messages = SceneMessages::default();
        if due(self.last_transform, TRANSFORM_PERIOD) {
            self.last_transform = Some(at);
            let stamp = Some(foxglove_timestamp(at));
            messages.transforms = Some(FrameTransforms {
                transforms: vec![
                    FrameTransform {
                        timestamp: stamp,
                        parent_frame_id: WORLD_FRAME.into(),
                        child_frame_id: PLANE_FRAME.into(),
                        translation: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
                        // The plane's y axis climbs: a wall (90°) stands on the world's x axis.
                        rotation: Some(rotation([1.0, 0.0, 0.0], self.tilt_rad)),
                    },
                    FrameTransform {
                        timestamp: stamp,
                        parent_frame_id: PLANE_FRAME.into(),
                        child_frame_id: ROBOT_FRAME.into(),
                        translation: Some(Vector3 { x: x_m, y: y_m, z: 0.0 }),
                        rotation: Some(rotation([0.0, 0.0, 1.0], heading_rad)),
                    },
                ],
            });
        }
        if due(self.last_scene, SCENE_PERIOD) {
            self.last_scene = Some(at);
            messages.scene = Some(scene_at(at));
        }
        messages
    }
}

/// The plane and the robot: the body and its wheels, in their frames.
fn scene_at(at: Duration) -> SceneUpdate {
    let upright = rotation([0.0, 0.0, 1.0], 0.0);
    let plane = SceneEntity {
        timestamp: Some(foxglove_timestamp(at)),
        frame_id: PLANE_FRAME.into(),
        id: "plane".into(),
        cubes: vec![CubePrimitive {
            pose: pose(0.0, 0.0, -0.005, upright),
            size: Some(Vector3 { x: 2.0 * PLANE_HALF_SIDE_M, y: 2.0 * PLANE_HALF_SIDE_M, z: 0.01 }),
            color: color(0.55, 0.57, 0.6, 0.6),
        }],
        ..SceneEntity::default()
    };
    let [length, width, height] = BODY_SIZE_M;
    // A cylinder's axis is its z: turned onto the body's y for a wheel.
    let axle = rotation([1.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
    let wheels = [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
        .map(|(ahead, left)| CylinderPrimitive {
            pose: pose(ahead * 0.35 * length, left * 0.5 * (width + WHEEL_WIDTH_M), WHEEL_RADIUS_M, axle),
            size: Some(Vector3 { x: 2.0 * WHEEL_RADIUS_M, y: 2.0 * WHEEL_RADIUS_M, z: WHEEL_WIDTH_M }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: color(0.1, 0.1, 0.1, 1.0),
        })
        .to_vec();
    let robot = SceneEntity {
        timestamp: Some(foxglove_timestamp(at)),
        frame_id: ROBOT_FRAME.into(),
        id: "robot".into(),
        frame_locked: true,
        cubes: vec![CubePrimitive {
            pose: pose(0.0, 0.0, WHEEL_RADIUS_M + 0.5 * height, upright),
            size: Some(Vector3 { x: length, y: width, z: height }),
            color: color(0.95, 0.55, 0.1, 1.0),
        }],
        cylinders: wheels,
        ..SceneEntity::default()
    };
    SceneUpdate { deletions: Vec::new(), entities: vec![plane, robot] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_every_20_ms_and_the_scene_every_second_of_run_time() {
        let mut scene = Scene::new(60f64.to_radians());
        let (mut transforms, mut scenes) = (0, 0);
        for ms in 0..=2000u64 {
            let sent = scene.true_pose(Duration::from_millis(ms), 0.0, 0.0, 0.0);
            transforms += usize::from(sent.transforms.is_some());
            scenes += usize::from(sent.scene.is_some());
        }
        assert_eq!((transforms, scenes), (101, 3));
    }

    #[test]
    fn the_plane_is_tilted_about_the_worlds_x_axis_and_the_robot_stands_on_its_pose() {
        let sent = Scene::new(90f64.to_radians()).true_pose(Duration::ZERO, 1.0, 2.0, 0.5);
        let transforms = sent.transforms.unwrap().transforms;
        let plane = transforms[0].rotation.unwrap();
        assert!((2.0 * plane.x.atan2(plane.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let robot = &transforms[1];
        assert_eq!((robot.parent_frame_id.as_str(), robot.child_frame_id.as_str()), (PLANE_FRAME, ROBOT_FRAME));
        let at = robot.translation.unwrap();
        assert_eq!((at.x, at.y), (1.0, 2.0));
        let yaw = robot.rotation.unwrap();
        assert!((2.0 * yaw.z.atan2(yaw.w) - 0.5).abs() < 1e-12);
    }
}
