//! The SimulatorNode over ROS 2 (ros2-client / RustDDS): the same topics and types as ROS 1's.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::sync::atomic::Ordering;

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::{Context, Node, Publisher};
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use tokio::sync::watch;

use super::{
    CameraFrame, Shared, SimFrame, SimNodeConfig, SimNodeError, camera_topics, changed_or_pending,
    task_state_json,
};
use crate::spatial::{Se3, matrix_to_quaternion_wxyz};
use crate::teleop::ros2::msgs;

fn error(e: impl std::fmt::Display) -> SimNodeError {
    SimNodeError::Ros2(e.to_string())
}

/// The participant, its node and the publishers.
pub(super) struct Ros2Node {
    _context: Context,
    _node: Node,
    joint_states: Publisher<msgs::JointState>,
    gripper_pose: Publisher<msgs::PoseStamped>,
    tf: Publisher<msgs::TFMessage>,
    task_state: Publisher<msgs::StringMessage>,
    _robot_description: Publisher<msgs::StringMessage>,
    /// Per camera: image_raw, camera_info.
    cameras: Vec<(Publisher<msgs::Image>, Publisher<msgs::CameraInfo>)>,
    detail: String,
}

fn name(topic: &str) -> Result<Name, SimNodeError> {
    Name::parse(topic).map_err(|e| SimNodeError::Invalid(format!("topic '{topic}': {e}")))
}

fn time(secs: f64) -> msgs::Time {
    let secs = secs.max(0.0);
    msgs::Time {
        sec: secs.floor() as i32,
        nanosec: ((secs - secs.floor()) * 1e9) as u32,
    }
}

fn header(secs: f64, frame_id: &str) -> msgs::Header {
    msgs::Header {
        stamp: time(secs),
        frame_id: frame_id.to_string(),
    }
}

fn transform_stamped(t: f64, child: &str, pose: &Se3) -> msgs::TransformStamped {
    msgs::TransformStamped {
        header: header(t, "world"),
        child_frame_id: child.to_string(),
        transform: msgs::Transform {
            translation: msgs::Point {
                x: pose.translation.x,
                y: pose.translation.y,
                z: pose.translation.z,
            },
            rotation: quaternion(pose),
        },
    }
}

fn quaternion(pose: &Se3) -> msgs::Quaternion {
    let q = matrix_to_quaternion_wxyz(&pose.rotation);
    msgs::Quaternion {
        x: q[1],
        y: q[2],
        z: q[3],
        w: q[0],
    }
}

impl Ros2Node {
    pub(super) fn open(
        config: &SimNodeConfig,
        robot_description: &str,
        with_images: bool,
    ) -> Result<Self, SimNodeError> {
        let mut builder = DomainParticipantBuilder::new(config.domain_id);
        if config.loopback_only {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().map_err(error)?;
        let context = Context::from_domain_participant(participant).map_err(error)?;
        let node_name = config.node_name.trim_start_matches('/');
        let mut node = context
            .new_node(
                NodeName::new("/", node_name).map_err(error)?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(error)?;
        let ns = &config.namespace;
        let data = QosProfile::publisher_default();
        let latched = QosProfile::publisher_default()
            .reliability(Reliability::Reliable {
                when_full: WhenFull::DEFAULT,
            })
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: 1 });
        let topic = |topic: &str, package: &str, type_name: &str, qos: &QosProfile| {
            node.create_topic(&name(topic)?, MessageTypeName::new(package, type_name), qos)
                .map_err(error)
        };
        let joint_topic = topic(
            &format!("{ns}/joint_states"),
            "sensor_msgs",
            "JointState",
            &data,
        )?;
        let pose_topic = topic(
            &format!("{ns}/gripper_pose"),
            "geometry_msgs",
            "PoseStamped",
            &data,
        )?;
        let tf_topic = topic("/tf", "tf2_msgs", "TFMessage", &data)?;
        let task_topic = topic(&format!("{ns}/task_state"), "std_msgs", "String", &latched)?;
        let urdf_topic = topic(
            &format!("{ns}/robot_description"),
            "std_msgs",
            "String",
            &latched,
        )?;
        let mut camera_topics_made = Vec::new();
        if with_images {
            for camera in &config.cameras {
                let (image_name, info_name) = camera_topics(ns, camera);
                camera_topics_made.push((
                    topic(&image_name, "sensor_msgs", "Image", &data)?,
                    topic(&info_name, "sensor_msgs", "CameraInfo", &data)?,
                ));
            }
        }
        let mut cameras = Vec::new();
        for (image_topic, info_topic) in &camera_topics_made {
            cameras.push((
                node.create_publisher(image_topic, Some(data.clone()))
                    .map_err(error)?,
                node.create_publisher(info_topic, Some(data.clone()))
                    .map_err(error)?,
            ));
        }
        let robot_description_pub: Publisher<msgs::StringMessage> = node
            .create_publisher(&urdf_topic, Some(latched.clone()))
            .map_err(error)?;
        robot_description_pub
            .publish(msgs::StringMessage {
                data: robot_description.to_string(),
            })
            .map_err(error)?;
        Ok(Self {
            cameras,
            joint_states: node
                .create_publisher(&joint_topic, Some(data.clone()))
                .map_err(error)?,
            gripper_pose: node
                .create_publisher(&pose_topic, Some(data.clone()))
                .map_err(error)?,
            tf: node
                .create_publisher(&tf_topic, Some(data.clone()))
                .map_err(error)?,
            task_state: node
                .create_publisher(&task_topic, Some(latched.clone()))
                .map_err(error)?,
            _robot_description: robot_description_pub,
            _node: node,
            _context: context,
            detail: format!(
                "DDS domain {}{}, publishing under {ns}",
                config.domain_id,
                if config.loopback_only {
                    " (loopback only)"
                } else {
                    ""
                }
            ),
        })
    }

    fn publish(&self, frame: &SimFrame, last_task_state: &mut String) -> Result<(), SimNodeError> {
        let t = frame.stamp_secs;
        self.joint_states
            .publish(msgs::JointState {
                header: header(t, ""),
                name: frame.joint_names.clone(),
                position: frame.joint_positions.clone(),
                velocity: frame.joint_velocities.clone(),
                effort: Vec::new(),
            })
            .map_err(error)?;
        let g = &frame.world_from_gripper;
        self.gripper_pose
            .publish(msgs::PoseStamped {
                header: header(t, "world"),
                pose: msgs::Pose {
                    position: msgs::Point {
                        x: g.translation.x,
                        y: g.translation.y,
                        z: g.translation.z,
                    },
                    orientation: quaternion(g),
                },
            })
            .map_err(error)?;
        let transforms = frame
            .transforms
            .iter()
            .map(|(child, pose)| transform_stamped(t, child, pose))
            .collect();
        self.tf
            .publish(msgs::TFMessage { transforms })
            .map_err(error)?;
        let task_state = task_state_json(frame);
        if task_state != *last_task_state {
            self.task_state
                .publish(msgs::StringMessage {
                    data: task_state.clone(),
                })
                .map_err(error)?;
            *last_task_state = task_state;
        }
        Ok(())
    }

    /// Every camera's image and info, and their optical frames on `/tf`.
    fn publish_images(&self, drawn: &CameraFrame) -> Result<(), SimNodeError> {
        let t = drawn.stamp_secs;
        let mut transforms = Vec::with_capacity(drawn.cameras.len());
        for (k, (image, info)) in self.cameras.iter().enumerate().take(drawn.cameras.len()) {
            let frame_id = drawn.optical_frame(k);
            image
                .publish(msgs::Image {
                    header: header(t, &frame_id),
                    height: drawn.height,
                    width: drawn.width,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: drawn.width * 3,
                    data: drawn.image(k).to_vec(),
                })
                .map_err(error)?;
            let (k_matrix, r_matrix, p_matrix) = drawn.camera_matrices(k);
            info.publish(msgs::CameraInfo {
                header: header(t, &frame_id),
                height: drawn.height,
                width: drawn.width,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                k: k_matrix,
                r: r_matrix,
                p: p_matrix,
                binning_x: 0,
                binning_y: 0,
                roi: msgs::RegionOfInterest::default(),
            })
            .map_err(error)?;
            transforms.push(transform_stamped(
                t,
                &frame_id,
                &drawn.cameras[k].world_from_optical,
            ));
        }
        self.tf
            .publish(msgs::TFMessage { transforms })
            .map_err(error)
    }

    pub(super) async fn run(
        self,
        mut frames: watch::Receiver<Option<Arc<SimFrame>>>,
        mut images: Option<watch::Receiver<Option<Arc<CameraFrame>>>>,
        mut stop: watch::Receiver<bool>,
        shared: Arc<Shared>,
    ) {
        shared.connected.store(true, Ordering::Relaxed);
        shared.set_detail(self.detail.clone());
        let mut last_task_state = String::new();
        loop {
            tokio::select! {
                _ = stop.changed() => return,
                changed = frames.changed() => {
                    if changed.is_err() {
                        return;
                    }
                    let frame = frames.borrow_and_update().clone();
                    if let Some(frame) = frame {
                        match self.publish(&frame, &mut last_task_state) {
                            Ok(()) => {
                                shared.published.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(why) => shared.set_detail(format!("publishing failed: {why}")),
                        }
                    }
                }
                drawn = changed_or_pending(&mut images) => {
                    if let Some(Some(drawn)) = drawn {
                        match self.publish_images(&drawn) {
                            Ok(()) => shared.count_images(),
                            Err(why) => shared.set_detail(format!("publishing images failed: {why}")),
                        }
                    }
                }
            }
        }
    }
}
