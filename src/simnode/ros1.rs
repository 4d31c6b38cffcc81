//! The SimulatorNode over ROS 1 (roslibrust, native TCPROS).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use tokio::sync::watch;

use super::{
    CameraFrame, Shared, SimFrame, SimNodeConfig, camera_topics, changed_or_pending,
    task_state_json,
};
use crate::spatial::{Se3, matrix_to_quaternion_wxyz};
use crate::teleop::ros1::connecting_detail;
use crate::teleop::ros1::msgs::{geometry_msgs, sensor_msgs, std_msgs, tf2_msgs};

struct Publishers {
    joint_states: roslibrust::ros1::Publisher<sensor_msgs::JointState>,
    gripper_pose: roslibrust::ros1::Publisher<geometry_msgs::PoseStamped>,
    tf: roslibrust::ros1::Publisher<tf2_msgs::TFMessage>,
    task_state: roslibrust::ros1::Publisher<std_msgs::String>,
    _robot_description: roslibrust::ros1::Publisher<std_msgs::String>,
    last_task_state: String,
    /// Per camera: image_raw, camera_info.
    cameras: Vec<(
        roslibrust::ros1::Publisher<sensor_msgs::Image>,
        roslibrust::ros1::Publisher<sensor_msgs::CameraInfo>,
    )>,
}

/// The most one connection attempt (the node and every publisher registered) may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

async fn connect(
    config: &SimNodeConfig,
    robot_description: &str,
    with_images: bool,
) -> Result<(roslibrust::ros1::NodeHandle, Publishers), String> {
    let node = tokio::time::timeout(
        Duration::from_secs(2),
        roslibrust::ros1::NodeHandle::new(&config.master_uri, &config.node_name),
    )
    .await
    .map_err(|_| "the master did not answer".to_string())?
    .map_err(|e| e.to_string())?;
    let ns = &config.namespace;
    let e = |e: roslibrust::ros1::NodeError| e.to_string();
    let robot_description_pub = node
        .advertise::<std_msgs::String>(&format!("{ns}/robot_description"), 1, true)
        .await
        .map_err(e)?;
    robot_description_pub
        .publish(&std_msgs::String {
            data: robot_description.to_string(),
        })
        .await
        .map_err(|e| e.to_string())?;
    let mut cameras = Vec::new();
    if with_images {
        for camera in &config.cameras {
            let (image_topic, info_topic) = camera_topics(ns, camera);
            cameras.push((
                node.advertise(&image_topic, 2, false).await.map_err(e)?,
                node.advertise(&info_topic, 2, false).await.map_err(e)?,
            ));
        }
    }
    let publishers = Publishers {
        joint_states: node
            .advertise(&format!("{ns}/joint_states"), 10, false)
            .await
            .map_err(e)?,
        gripper_pose: node
            .advertise(&format!("{ns}/gripper_pose"), 10, false)
            .await
            .map_err(e)?,
        tf: node.advertise("/tf", 10, false).await.map_err(e)?,
        task_state: node
            .advertise(&format!("{ns}/task_state"), 1, true)
            .await
            .map_err(e)?,
        _robot_description: robot_description_pub,
        last_task_state: String::new(),
        cameras,
    };
    Ok((node, publishers))
}

fn stamp(secs: f64) -> roslibrust::codegen::integral_types::Time {
    let secs = secs.max(0.0);
    roslibrust::codegen::integral_types::Time {
        secs: secs.floor() as i32,
        nsecs: ((secs - secs.floor()) * 1e9) as i32,
    }
}

fn header(secs: f64, frame_id: &str) -> std_msgs::Header {
    std_msgs::Header {
        seq: 0,
        stamp: stamp(secs),
        frame_id: frame_id.to_string(),
    }
}

fn transform_stamped(t: f64, child: &str, pose: &Se3) -> geometry_msgs::TransformStamped {
    geometry_msgs::TransformStamped {
        header: header(t, "world"),
        child_frame_id: child.to_string(),
        transform: geometry_msgs::Transform {
            translation: geometry_msgs::Vector3 {
                x: pose.translation.x,
                y: pose.translation.y,
                z: pose.translation.z,
            },
            rotation: ros_quaternion(pose),
        },
    }
}

fn ros_quaternion(pose: &Se3) -> geometry_msgs::Quaternion {
    let q = matrix_to_quaternion_wxyz(&pose.rotation);
    geometry_msgs::Quaternion {
        x: q[1],
        y: q[2],
        z: q[3],
        w: q[0],
    }
}

impl Publishers {
    async fn publish(&mut self, frame: &SimFrame) -> Result<(), String> {
        let t = frame.stamp_secs;
        self.joint_states
            .publish(&sensor_msgs::JointState {
                header: header(t, ""),
                name: frame.joint_names.clone(),
                position: frame.joint_positions.clone(),
                velocity: frame.joint_velocities.clone(),
                effort: Vec::new(),
            })
            .await
            .map_err(|e| e.to_string())?;
        let g = &frame.world_from_gripper;
        self.gripper_pose
            .publish(&geometry_msgs::PoseStamped {
                header: header(t, "world"),
                pose: geometry_msgs::Pose {
                    position: geometry_msgs::Point {
                        x: g.translation.x,
                        y: g.translation.y,
                        z: g.translation.z,
                    },
                    orientation: ros_quaternion(g),
                },
            })
            .await
            .map_err(|e| e.to_string())?;
        let transforms = frame
            .transforms
            .iter()
            .map(|(child, pose)| transform_stamped(t, child, pose))
            .collect();
        self.tf
            .publish(&tf2_msgs::TFMessage { transforms })
            .await
            .map_err(|e| e.to_string())?;
        let task_state = task_state_json(frame);
        // latched and published on change, as a state topic
        if task_state != self.last_task_state {
            self.task_state
                .publish(&std_msgs::String {
                    data: task_state.clone(),
                })
                .await
                .map_err(|e| e.to_string())?;
            self.last_task_state = task_state;
        }
        Ok(())
    }

    /// Every camera's image and info, and their optical frames on `/tf`.
    async fn publish_images(&mut self, drawn: &CameraFrame) -> Result<(), String> {
        let t = drawn.stamp_secs;
        let mut transforms = Vec::with_capacity(drawn.cameras.len());
        for (k, (image, info)) in self.cameras.iter().enumerate().take(drawn.cameras.len()) {
            let frame_id = drawn.optical_frame(k);
            image
                .publish(&sensor_msgs::Image {
                    header: header(t, &frame_id),
                    height: drawn.height,
                    width: drawn.width,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: drawn.width * 3,
                    data: drawn.image(k).to_vec(),
                })
                .await
                .map_err(|e| e.to_string())?;
            let (k_matrix, r_matrix, p_matrix) = drawn.camera_matrices(k);
            info.publish(&sensor_msgs::CameraInfo {
                header: header(t, &frame_id),
                height: drawn.height,
                width: drawn.width,
                distortion_model: "plumb_bob".into(),
                D: vec![0.0; 5],
                K: k_matrix,
                R: r_matrix,
                P: p_matrix,
                binning_x: 0,
                binning_y: 0,
                roi: sensor_msgs::RegionOfInterest::default(),
            })
            .await
            .map_err(|e| e.to_string())?;
            transforms.push(transform_stamped(
                t,
                &frame_id,
                &drawn.cameras[k].world_from_optical,
            ));
        }
        self.tf
            .publish(&tf2_msgs::TFMessage { transforms })
            .await
            .map_err(|e| e.to_string())
    }
}

pub(super) async fn run(
    config: SimNodeConfig,
    robot_description: String,
    mut frames: watch::Receiver<Option<Arc<SimFrame>>>,
    mut images: Option<watch::Receiver<Option<Arc<CameraFrame>>>>,
    mut stop: watch::Receiver<bool>,
    shared: Arc<Shared>,
) {
    let with_images = images.is_some();
    let retry = Duration::from_secs_f64(config.retry_secs);
    let mut attempts = 0u64;
    let mut last_failure: Option<String> = None;
    while !*stop.borrow() {
        shared.connected.store(false, Ordering::Relaxed);
        attempts += 1;
        shared.set_detail(connecting_detail(
            &config.master_uri,
            attempts,
            last_failure.as_deref(),
        ));
        // The whole handshake has a deadline, not only the first call: a master that accepts
        // the node and then stops answering (XML-RPC has no timeout of its own) gets a retry,
        // not a node that says "connecting" for ever.
        let attempt = tokio::select! {
            _ = stop.changed() => return,
            attempt = tokio::time::timeout(
                CONNECT_TIMEOUT,
                connect(&config, &robot_description, with_images),
            ) => attempt.unwrap_or_else(|_| Err(format!(
                "registering the node and its topics took over {} s",
                CONNECT_TIMEOUT.as_secs()
            ))),
        };
        let (node, mut publishers) = match attempt {
            Ok(connected) => connected,
            Err(why) => {
                shared.set_detail(format!(
                    "ROS master at {}: {why}; retrying",
                    config.master_uri
                ));
                last_failure = Some(why);
                tokio::select! {
                    _ = stop.changed() => return,
                    _ = tokio::time::sleep(retry) => continue,
                }
            }
        };
        shared.connected.store(true, Ordering::Relaxed);
        shared.set_detail(format!("publishing under {}", config.namespace));
        attempts = 0;
        let lost = loop {
            tokio::select! {
                _ = stop.changed() => return,
                changed = frames.changed() => {
                    if changed.is_err() {
                        return;
                    }
                    let frame = frames.borrow_and_update().clone();
                    if let Some(frame) = frame {
                        if let Err(why) = publishers.publish(&frame).await {
                            break format!("publishing failed: {why}");
                        }
                        shared.published.fetch_add(1, Ordering::Relaxed);
                    }
                }
                drawn = changed_or_pending(&mut images) => {
                    if let Some(Some(drawn)) = drawn {
                        if let Err(why) = publishers.publish_images(&drawn).await {
                            break format!("publishing images failed: {why}");
                        }
                        shared.count_images();
                    }
                }
            }
            if !node.is_ok() {
                break "lost the ROS node".to_string();
            }
        };
        shared.set_detail(format!("{lost}; reconnecting"));
        last_failure = Some(lost);
        drop(publishers);
        drop(node);
        tokio::select! {
            _ = stop.changed() => return,
            _ = tokio::time::sleep(retry) => {}
        }
    }
}
