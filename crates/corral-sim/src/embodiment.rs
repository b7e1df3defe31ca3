//! Robot embodiments: a URDF (structure, limits, shapes, inertia) plus a small TOML declaration
//! (which joints are actuated, the end effector, the gripper, the action spaces, the cameras,
//! the control rate, the home pose), loaded and checked before anything is simulated.
//!
//! Adding a robot is adding `config/robots/<name>.urdf` and `config/robots/<name>.toml`: every
//! file of that directory is embedded in the library at build time (see `build.rs`), and
//! [`load_dir`] + [`register`] add robots from any directory at run time, without rebuilding.
//!
//! A declaration:
//!
//! ```toml
//! urdf = "franka.urdf"           # optional; default `<name>.urdf` next to the declaration
//! base_link = "panda_link0"      # fixed to the world origin; the base frame of every pose
//! ee_link = "panda_hand"         # optional: the end-effector link (arms)
//! tcp_offset_m = [0, 0, 0.1034]  # tool centre point in the ee link's frame, metres
//! control_rate_hz = 50.0         # control steps per second
//! joints = ["panda_joint1", …]   # actuated joints, in order (revolute or prismatic)
//! home = [0.0, -0.785, …]        # home position per joint, rad or m, within the limits
//!
//! [motor]                        # joint position servo (acceleration-based spring-damper),
//! stiffness = 1600.0             # 1/s²; torque-limited by each joint's URDF effort limit
//! damping = 80.0                 # 1/s
//!
//! [gripper]                      # optional
//! joints = ["panda_finger_joint1", "panda_finger_joint2"]   # prismatic, one per finger
//! max_width_m = 0.08             # opening with the fingers at their upper limits, metres
//! max_force_n = 70.0             # squeeze force per finger, N
//!
//! [[action_spaces]]              # the first one is the default
//! kind = "end_effector_delta"    # [dx, dy, dz] m + [rx, ry, rz] rad (+ gripper 0..1)
//! max_translation_m = 0.01       # per control step, per axis
//! max_rotation_rad = 0.05        # per control step, per axis
//! axes = ["x", "y", "z", "rx", "ry", "rz"]   # optional: the axes IK controls (others are
//!                                            # bounded to 0), default all six
//! [[action_spaces]]
//! kind = "joint_positions"       # joint targets within the URDF limits (+ gripper 0..1)
//! # also: kind = "joint_efforts" (URDF effort limits), kind = "discrete" with `n` and
//! # `force` (N or N·m on the first joint: choice 0 pushes −force, n − 1 pushes +force)
//!
//! [[cameras]]
//! name = "front"
//! eye = [1.35, 0.0, 0.75]        # metres, in the world (base) frame, or in `link`'s frame
//! target = [0.45, 0.0, 0.05]     # the point looked at, same frame
//! up = [0.0, 0.0, 1.0]           # up in the image, same frame
//! fov_y_deg = 50.0               # vertical field of view, degrees
//! link = "panda_hand"            # optional: the camera rides on this link
//! ```
//!
//! Checks (each error names the file and the element): the URDF parses; every joint's parent and
//! child links exist and no link has two parents; every declared joint (arm and gripper) exists,
//! is revolute or prismatic and has a `<limit>` with finite `lower < upper`, positive finite
//! effort and velocity; every named link (base, end effector, cameras) exists and carries a body
//! (a link with no collision, visual or inertial is merged away by the loader); `home` has one
//! value per joint within its limits; numbers are finite and positive where they must be.

use std::path::Path;

use serde::Deserialize;

use crate::SimError;

include!(concat!(env!("OUT_DIR"), "/robots.rs"));

/// Where the built-in robot files live in the source tree (named in errors).
pub const BUILTIN_DIR: &str = "config/robots";

/// Kind of an actuated joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation; positions in radians.
    Revolute,
    /// Translation; positions in metres.
    Prismatic,
}

/// One actuated joint as the URDF defines it.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// Joint name.
    pub name: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Lower position limit, rad or m.
    pub lower: f64,
    /// Upper position limit, rad or m.
    pub upper: f64,
    /// Effort limit, N·m or N.
    pub effort: f64,
    /// Speed limit, rad/s or m/s.
    pub velocity: f64,
}

/// The declaration file (`<name>.toml`), as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Declaration {
    /// URDF file name, relative to the declaration; default `<name>.urdf`.
    #[serde(default)]
    pub urdf: Option<String>,
    /// The link fixed to the world origin.
    pub base_link: String,
    /// The end-effector link, for arms.
    #[serde(default)]
    pub ee_link: Option<String>,
    /// Tool centre point in the end-effector link's frame, metres.
    #[serde(default)]
    pub tcp_offset_m: [f64; 3],
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Actuated joints, in order.
    pub joints: Vec<String>,
    /// Home position per joint, rad or m.
    pub home: Vec<f64>,
    /// Joint position servo gains.
    #[serde(default)]
    pub motor: MotorGains,
    /// The gripper, if any.
    #[serde(default)]
    pub gripper: Option<GripperDecl>,
    /// The action spaces offered; the first is the default.
    pub action_spaces: Vec<ActionSpaceDecl>,
    /// Cameras.
    #[serde(default)]
    pub cameras: Vec<CameraDecl>,
}

/// Gains of the joint position servo (rapier's acceleration-based motor model).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorGains {
    /// Spring, 1/s² (acceleration per unit of position error).
    pub stiffness: f64,
    /// Damper, 1/s (acceleration per unit of velocity error).
    pub damping: f64,
}

impl Default for MotorGains {
    fn default() -> Self {
        Self {
            stiffness: 1600.0,
            damping: 80.0,
        }
    }
}

/// A parallel gripper.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperDecl {
    /// Finger joints (prismatic), one per finger; position 0 = closed.
    pub joints: Vec<String>,
    /// Opening between the fingers at their upper limits, metres.
    pub max_width_m: f64,
    /// Largest squeeze force of each finger, N.
    pub max_force_n: f64,
}

/// One action space an embodiment offers.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ActionSpaceDecl {
    /// End-effector delta per control step, solved by inverse kinematics.
    EndEffectorDelta {
        /// Largest translation per step and axis, metres.
        max_translation_m: f64,
        /// Largest rotation per step and axis, radians.
        max_rotation_rad: f64,
        /// The axes IK controls, of `x y z rx ry rz`; the others are bounded to 0.
        #[serde(default)]
        axes: Option<Vec<String>>,
    },
    /// Joint position targets within the URDF limits (+ gripper 0..1 if there is one).
    JointPositions,
    /// Joint efforts within the URDF effort limits.
    JointEfforts,
    /// `n` choices of a force on the first joint.
    Discrete {
        /// Number of choices (≥ 2).
        n: u32,
        /// Force magnitude, N or N·m.
        force: f64,
    },
}

impl ActionSpaceDecl {
    /// The short name used in task ids and errors.
    pub fn name(&self) -> &'static str {
        match self {
            ActionSpaceDecl::EndEffectorDelta { .. } => "end_effector_delta",
            ActionSpaceDecl::JointPositions => "joint_positions",
            ActionSpaceDecl::JointEfforts => "joint_efforts",
            ActionSpaceDecl::Discrete { .. } => "discrete",
        }
    }
}

/// A camera: fixed in the world or carried by a link.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDecl {
    /// Camera name, e.g. `front`, `wrist`.
    pub name: String,
    /// The link carrying the camera; `None` = fixed in the world (base) frame.
    #[serde(default)]
    pub link: Option<String>,
    /// Eye position, metres, in the world or the link's frame.
    pub eye: [f64; 3],
    /// The point looked at, same frame.
    pub target: [f64; 3],
    /// Up in the image, same frame.
    pub up: [f64; 3],
    /// Vertical field of view, degrees.
    pub fov_y_deg: f64,
}

/// A loaded and checked embodiment.
#[derive(Debug, Clone)]
pub struct Embodiment {
    /// Name (the declaration's file stem), e.g. `franka`.
    pub name: String,
    /// The declaration.
    pub declaration: Declaration,
    /// Path of the declaration, for messages.
    pub declaration_file: String,
    /// Path of the URDF, for messages.
    pub urdf_file: String,
    /// The declared joints, in order, with their URDF limits.
    pub joints: Vec<JointInfo>,
    /// The gripper's finger joints, in order (empty without a gripper).
    pub finger_joints: Vec<JointInfo>,
    /// The URDF text, as read (stored with the dataset so an episode's robot is known exactly).
    pub urdf_text: String,
    /// The declaration text, as read.
    pub declaration_text: String,
    /// The parsed URDF.
    pub(crate) robot: rapier3d_urdf::urdf_rs::Robot,
}

/// A one-degree-of-freedom joint and the link it moves, as the URDF states them: what a
/// reduced-coordinate chain needs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ChainLink {
    /// The joint, with its limits.
    pub(crate) joint: JointInfo,
    /// Parent link name.
    pub(crate) parent: String,
    /// Joint axis in the joint frame (unit vector).
    pub(crate) axis: [f64; 3],
    /// Joint origin in the parent link's frame, metres (the URDF origin's `xyz`).
    pub(crate) origin: [f64; 3],
    /// Mass of the child link, kg.
    pub(crate) mass: f64,
    /// Centre of mass in the child link's frame, metres.
    pub(crate) com: [f64; 3],
    /// Principal moments of inertia `[ixx, iyy, izz]` about the centre of mass, kg·m².
    pub(crate) inertia: [f64; 3],
}

impl Embodiment {
    /// Whether the robot has a gripper.
    pub fn has_gripper(&self) -> bool {
        self.declaration.gripper.is_some()
    }

    /// Whether the robot has an end effector (an arm).
    pub fn is_arm(&self) -> bool {
        self.declaration.ee_link.is_some()
    }

    /// Joint `name` and its child link as the URDF states them. Only joints whose origin has no
    /// rotation and whose child's inertia is diagonal are accepted (what the classic-control
    /// chains are made of); anything else is an error naming the joint.
    pub(crate) fn chain_link(&self, name: &str) -> Result<ChainLink, SimError> {
        let err = |reason: String| SimError::Embodiment {
            file: self.urdf_file.clone(),
            element: format!("joint {name:?}"),
            reason,
        };
        let joint = self
            .robot
            .joints
            .iter()
            .find(|j| j.name == name)
            .ok_or_else(|| err("no such joint".to_owned()))?;
        let info = self
            .joints
            .iter()
            .find(|j| j.name == name)
            .cloned()
            .ok_or_else(|| err("not one of the declared joints".to_owned()))?;
        if joint.origin.rpy.0 != [0.0; 3] {
            return Err(err(
                "a rotated joint origin is not supported here".to_owned()
            ));
        }
        let child = self
            .robot
            .links
            .iter()
            .find(|l| l.name == joint.child.link)
            .ok_or_else(|| err(format!("child link {:?} does not exist", joint.child.link)))?;
        let i = &child.inertial;
        if i.origin.rpy.0 != [0.0; 3]
            || i.inertia.ixy != 0.0
            || i.inertia.ixz != 0.0
            || i.inertia.iyz != 0.0
        {
            return Err(err(format!(
                "link {:?}: only a diagonal inertia with an unrotated origin is supported here",
                child.name
            )));
        }
        let values = [i.mass.value, i.inertia.ixx, i.inertia.iyy, i.inertia.izz];
        if values.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(err(format!(
                "link {:?}: mass and inertia must be finite and > 0",
                child.name
            )));
        }
        Ok(ChainLink {
            joint: info,
            parent: joint.parent.link.clone(),
            axis: joint.axis.xyz.0,
            origin: joint.origin.xyz.0,
            mass: i.mass.value,
            com: i.origin.xyz.0,
            inertia: [i.inertia.ixx, i.inertia.iyy, i.inertia.izz],
        })
    }

    /// The declared action space of this kind name, if offered.
    pub fn action_space(&self, name: &str) -> Option<&ActionSpaceDecl> {
        self.declaration
            .action_spaces
            .iter()
            .find(|a| a.name() == name)
    }
}

/// The names of the built-in embodiments (the declarations embedded from `config/robots/`),
/// sorted.
pub fn builtin_names() -> Vec<String> {
    EMBEDDED_ROBOT_FILES
        .iter()
        .filter_map(|(file, _)| file.strip_suffix(".toml"))
        .map(str::to_owned)
        .collect()
}

/// The built-in embodiment `name`, loaded and checked.
pub fn builtin(name: &str) -> Result<Embodiment, SimError> {
    let toml_name = format!("{name}.toml");
    let Some((_, text)) = EMBEDDED_ROBOT_FILES.iter().find(|(f, _)| *f == toml_name) else {
        return Err(SimError::UnknownEmbodiment {
            name: name.to_owned(),
            known: known_names(),
        });
    };
    parse(name, &format!("{BUILTIN_DIR}/{toml_name}"), text, |file| {
        EMBEDDED_ROBOT_FILES
            .iter()
            .find(|(f, _)| *f == file)
            .map(|(_, t)| ((*t).to_owned(), format!("{BUILTIN_DIR}/{file}")))
            .ok_or_else(|| format!("no file {BUILTIN_DIR}/{file} is embedded"))
    })
}

/// Every embodiment declared in directory `dir` (each `<name>.toml` with its URDF), sorted by
/// name. The first malformed file is an error naming it.
pub fn load_dir(dir: &Path) -> Result<Vec<Embodiment>, SimError> {
    let io_error = |path: &Path, e: std::io::Error| SimError::Embodiment {
        file: path.display().to_string(),
        element: "file".to_owned(),
        reason: e.to_string(),
    };
    let mut declarations = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| io_error(dir, e))? {
        let path = entry.map_err(|e| io_error(dir, e))?.path();
        if path.extension().and_then(|e| e.to_str()) == Some("toml")
            && let Some(stem) = path.file_stem().and_then(|s| s.to_str())
        {
            declarations.push((stem.to_owned(), path));
        }
    }
    declarations.sort();
    declarations
        .iter()
        .map(|(name, path)| {
            let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
            parse(name, &path.display().to_string(), &text, |file| {
                let urdf = dir.join(file);
                std::fs::read_to_string(&urdf)
                    .map(|t| (t, urdf.display().to_string()))
                    .map_err(|e| e.to_string())
            })
        })
        .collect()
}

static REGISTERED: std::sync::Mutex<Vec<Embodiment>> = std::sync::Mutex::new(Vec::new());

/// Makes `embodiments` (e.g. from [`load_dir`]) known to [`find`] and so to the task registry,
/// for the rest of the process; a name already registered is replaced. Built-in names cannot
/// be replaced (they win in [`find`]).
pub fn register(embodiments: Vec<Embodiment>) {
    let mut registered = REGISTERED.lock().unwrap_or_else(|e| e.into_inner());
    for e in embodiments {
        registered.retain(|r| r.name != e.name);
        registered.push(e);
    }
}

/// The registered (non-built-in) embodiments.
pub(crate) fn registered() -> Vec<Embodiment> {
    REGISTERED.lock().unwrap_or_else(|e| e.into_inner()).clone()
}

/// The embodiment `name`: built in, else registered.
pub fn find(name: &str) -> Result<Embodiment, SimError> {
    if builtin_names().iter().any(|n| n == name) {
        return builtin(name);
    }
    registered()
        .into_iter()
        .find(|e| e.name == name)
        .ok_or_else(|| SimError::UnknownEmbodiment {
            name: name.to_owned(),
            known: known_names(),
        })
}

fn known_names() -> Vec<String> {
    let mut names = builtin_names();
    names.extend(registered().into_iter().map(|e| e.name));
    names
}

/// Parses and checks one embodiment: the declaration `text` (from `file`, for messages) and the
/// URDF that `read_urdf(file name)` returns as `(contents, path for messages)`.
pub fn parse(
    name: &str,
    file: &str,
    text: &str,
    read_urdf: impl Fn(&str) -> Result<(String, String), String>,
) -> Result<Embodiment, SimError> {
    let decl_err = |element: &str, reason: String| SimError::Embodiment {
        file: file.to_owned(),
        element: element.to_owned(),
        reason,
    };
    let declaration: Declaration =
        toml::from_str(text).map_err(|e| decl_err("declaration", e.to_string()))?;
    let urdf_name = declaration
        .urdf
        .clone()
        .unwrap_or_else(|| format!("{name}.urdf"));
    let (urdf_text, urdf_file) =
        read_urdf(&urdf_name).map_err(|reason| decl_err("urdf", reason))?;
    let urdf_err = |element: String, reason: String| SimError::Embodiment {
        file: urdf_file.clone(),
        element,
        reason,
    };
    let robot = rapier3d_urdf::urdf_rs::read_from_string(&urdf_text)
        .map_err(|e| urdf_err("robot".to_owned(), e.to_string()))?;
    check_structure(&robot, &urdf_err)?;

    let joint_info = |joint_name: &str, key: &str| -> Result<JointInfo, SimError> {
        let Some(joint) = robot.joints.iter().find(|j| j.name == joint_name) else {
            return Err(decl_err(
                &format!("{key} joint {joint_name:?}"),
                format!("no such joint in {urdf_file}"),
            ));
        };
        check_joint(joint, &urdf_err)
    };
    let joints = declaration
        .joints
        .iter()
        .map(|j| joint_info(j, "joints:"))
        .collect::<Result<Vec<_>, _>>()?;
    if joints.is_empty() {
        return Err(decl_err("joints", "no joints declared".to_owned()));
    }
    let finger_joints = match &declaration.gripper {
        None => Vec::new(),
        Some(g) => {
            let fingers = g
                .joints
                .iter()
                .map(|j| joint_info(j, "gripper.joints:"))
                .collect::<Result<Vec<_>, _>>()?;
            if fingers.is_empty() || fingers.iter().any(|f| f.kind != JointKind::Prismatic) {
                return Err(decl_err(
                    "gripper.joints",
                    "a gripper needs at least one prismatic finger joint".to_owned(),
                ));
            }
            for (key, v) in [
                ("max_width_m", g.max_width_m),
                ("max_force_n", g.max_force_n),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(decl_err(
                        &format!("gripper.{key}"),
                        format!("{v} must be finite and > 0"),
                    ));
                }
            }
            fingers
        }
    };

    // Links named by the declaration must exist and carry a body.
    let mut links: Vec<(String, &str)> = vec![("base_link".to_owned(), &declaration.base_link)];
    if let Some(ee) = &declaration.ee_link {
        links.push(("ee_link".to_owned(), ee));
    }
    for cam in &declaration.cameras {
        if let Some(link) = &cam.link {
            links.push((format!("cameras.{}.link", cam.name), link));
        }
    }
    for (key, link) in links {
        match robot.links.iter().find(|l| l.name == link) {
            None => {
                return Err(decl_err(
                    &format!("{key} {link:?}"),
                    format!("no such link in {urdf_file}"),
                ));
            }
            Some(l)
                if l.visual.is_empty()
                    && l.collision.is_empty()
                    && l.inertial.mass.value == 0.0 =>
            {
                return Err(decl_err(
                    &format!("{key} {link:?}"),
                    "the link has no collision, visual or inertial, so it has no body".to_owned(),
                ));
            }
            Some(_) => {}
        }
    }

    if declaration.home.len() != joints.len() {
        return Err(decl_err(
            "home",
            format!(
                "{} values for {} joints",
                declaration.home.len(),
                joints.len()
            ),
        ));
    }
    for (h, j) in declaration.home.iter().zip(&joints) {
        if !(h.is_finite() && *h >= j.lower && *h <= j.upper) {
            return Err(decl_err(
                "home",
                format!(
                    "joint {:?}: {h} is outside its limits [{}, {}]",
                    j.name, j.lower, j.upper
                ),
            ));
        }
    }
    let rate = declaration.control_rate_hz;
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(decl_err(
            "control_rate_hz",
            format!("{rate} must be in (0, 1000]"),
        ));
    }
    let MotorGains { stiffness, damping } = declaration.motor;
    if !(stiffness.is_finite() && stiffness >= 0.0 && damping.is_finite() && damping >= 0.0) {
        return Err(decl_err(
            "motor",
            format!("stiffness {stiffness} and damping {damping} must be finite and ≥ 0"),
        ));
    }
    if declaration.tcp_offset_m.iter().any(|v| !v.is_finite()) {
        return Err(decl_err("tcp_offset_m", "not finite".to_owned()));
    }
    if declaration.action_spaces.is_empty() {
        return Err(decl_err(
            "action_spaces",
            "at least one action space must be declared".to_owned(),
        ));
    }
    for space in &declaration.action_spaces {
        match space {
            ActionSpaceDecl::EndEffectorDelta {
                max_translation_m,
                max_rotation_rad,
                axes,
            } => {
                if declaration.ee_link.is_none() {
                    return Err(decl_err(
                        "action_spaces.end_effector_delta",
                        "needs an ee_link".to_owned(),
                    ));
                }
                for v in [max_translation_m, max_rotation_rad] {
                    if !(v.is_finite() && *v > 0.0) {
                        return Err(decl_err(
                            "action_spaces.end_effector_delta",
                            format!("bound {v} must be finite and > 0"),
                        ));
                    }
                }
                if let Some(axes) = axes
                    && let Some(bad) = axes.iter().find(|a| ee_axis_index(a).is_none())
                {
                    return Err(decl_err(
                        "action_spaces.end_effector_delta.axes",
                        format!("unknown axis {bad:?}; use x y z rx ry rz"),
                    ));
                }
            }
            ActionSpaceDecl::Discrete { n, force } => {
                if *n < 2 || !(force.is_finite() && *force > 0.0) {
                    return Err(decl_err(
                        "action_spaces.discrete",
                        format!("n = {n} must be ≥ 2 and force = {force} finite and > 0"),
                    ));
                }
            }
            ActionSpaceDecl::JointPositions | ActionSpaceDecl::JointEfforts => {}
        }
    }
    for cam in &declaration.cameras {
        let finite = cam
            .eye
            .iter()
            .chain(&cam.target)
            .chain(&cam.up)
            .all(|v| v.is_finite());
        if !(finite && cam.fov_y_deg > 0.0 && cam.fov_y_deg < 180.0) {
            return Err(decl_err(
                &format!("cameras.{}", cam.name),
                "eye/target/up must be finite and fov_y_deg in (0, 180)".to_owned(),
            ));
        }
    }
    let mut names: Vec<&str> = declaration
        .cameras
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    names.sort_unstable();
    if names.windows(2).any(|w| w[0] == w[1]) || names.iter().any(|n| n.is_empty()) {
        return Err(decl_err(
            "cameras",
            "camera names must be non-empty and unique".to_owned(),
        ));
    }

    Ok(Embodiment {
        name: name.to_owned(),
        declaration,
        declaration_file: file.to_owned(),
        urdf_file,
        joints,
        finger_joints,
        urdf_text,
        declaration_text: text.to_owned(),
        robot,
    })
}

/// Index of an end-effector axis name in `[dx, dy, dz, rx, ry, rz]`.
pub(crate) fn ee_axis_index(axis: &str) -> Option<usize> {
    ["x", "y", "z", "rx", "ry", "rz"]
        .iter()
        .position(|a| *a == axis)
}

/// Every joint names existing links, and no link has two parents (the loader indexes links by
/// name and would panic otherwise).
fn check_structure(
    robot: &rapier3d_urdf::urdf_rs::Robot,
    err: &impl Fn(String, String) -> SimError,
) -> Result<(), SimError> {
    let has_link = |name: &str| robot.links.iter().any(|l| l.name == name);
    let mut children: Vec<&str> = Vec::new();
    for joint in &robot.joints {
        for (role, link) in [("parent", &joint.parent.link), ("child", &joint.child.link)] {
            if !has_link(link) {
                return Err(err(
                    format!("joint {:?}", joint.name),
                    format!("{role} link {link:?} does not exist"),
                ));
            }
        }
        if children.contains(&joint.child.link.as_str()) {
            return Err(err(
                format!("joint {:?}", joint.name),
                format!("link {:?} already has a parent joint", joint.child.link),
            ));
        }
        children.push(&joint.child.link);
    }
    Ok(())
}

/// An actuated joint: revolute or prismatic with sane limits.
fn check_joint(
    joint: &rapier3d_urdf::urdf_rs::Joint,
    err: &impl Fn(String, String) -> SimError,
) -> Result<JointInfo, SimError> {
    use rapier3d_urdf::urdf_rs::JointType;
    let element = format!("joint {:?}", joint.name);
    let kind = match joint.joint_type {
        JointType::Revolute => JointKind::Revolute,
        JointType::Prismatic => JointKind::Prismatic,
        ref other => {
            return Err(err(
                element,
                format!("type {other:?} cannot be actuated; use revolute or prismatic"),
            ));
        }
    };
    let l = &joint.limit;
    if l.lower == 0.0 && l.upper == 0.0 && l.effort == 0.0 && l.velocity == 0.0 {
        return Err(err(element, "missing <limit> element".to_owned()));
    }
    if !(l.lower.is_finite() && l.upper.is_finite()) {
        return Err(err(
            element,
            format!(
                "limits must be finite, got lower {} and upper {}",
                l.lower, l.upper
            ),
        ));
    }
    if l.lower > l.upper {
        return Err(err(
            element,
            format!("lower limit {} > upper limit {}", l.lower, l.upper),
        ));
    }
    if l.lower == l.upper {
        return Err(err(
            element,
            format!(
                "lower limit {} = upper limit: the joint cannot move",
                l.lower
            ),
        ));
    }
    for (key, v) in [("effort", l.effort), ("velocity", l.velocity)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(err(
                element,
                format!("{key} limit {v} must be finite and > 0"),
            ));
        }
    }
    let axis = joint.axis.xyz.0;
    if axis.iter().any(|v| !v.is_finite()) || axis.iter().all(|v| *v == 0.0) {
        return Err(err(element, format!("axis {axis:?} is not a direction")));
    }
    Ok(JointInfo {
        name: joint.name.clone(),
        kind,
        lower: l.lower,
        upper: l.upper,
        effort: l.effort,
        velocity: l.velocity,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn franka_files() -> (String, String) {
        let get = |f: &str| {
            EMBEDDED_ROBOT_FILES
                .iter()
                .find(|(n, _)| *n == f)
                .map(|(_, t)| (*t).to_owned())
                .unwrap()
        };
        (get("franka.toml"), get("franka.urdf"))
    }

    fn parse_with(toml: &str, urdf: &str) -> Result<Embodiment, SimError> {
        let urdf = urdf.to_owned();
        parse("franka", "config/robots/franka.toml", toml, move |f| {
            Ok((urdf.clone(), format!("config/robots/{f}")))
        })
    }

    #[test]
    fn every_builtin_loads() {
        let names = builtin_names();
        assert!(names.contains(&"franka".to_owned()), "{names:?}");
        for name in names {
            let e = builtin(&name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(e.joints.len(), e.declaration.home.len());
        }
        let franka = builtin("franka").unwrap();
        assert_eq!(franka.joints.len(), 7);
        assert_eq!(franka.finger_joints.len(), 2);
        assert!(matches!(
            builtin("r2d2"),
            Err(SimError::UnknownEmbodiment { .. })
        ));
    }

    #[test]
    fn bad_limits_are_refused_naming_file_and_joint() {
        let (toml, urdf) = franka_files();
        let swapped = urdf.replace(
            r#"lower="-3.0718" upper="-0.0698""#,
            r#"lower="1.2" upper="-0.3""#,
        );
        let err = parse_with(&toml, &swapped).unwrap_err().to_string();
        assert_eq!(
            err,
            r#"config/robots/franka.urdf: joint "panda_joint4": lower limit 1.2 > upper limit -0.3"#
        );
        let nan = urdf.replace(r#"lower="-3.0718""#, r#"lower="NaN""#);
        let err = parse_with(&toml, &nan).unwrap_err().to_string();
        assert!(
            err.starts_with(
                r#"config/robots/franka.urdf: joint "panda_joint4": limits must be finite"#
            ),
            "{err}"
        );
        let missing = urdf.replace(
            r#"<limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>"#,
            "",
        );
        let err = parse_with(&toml, &missing).unwrap_err().to_string();
        assert_eq!(
            err,
            r#"config/robots/franka.urdf: joint "panda_joint4": missing <limit> element"#
        );
    }

    #[test]
    fn missing_joint_and_unknown_link_are_refused() {
        let (toml, urdf) = franka_files();
        let renamed = urdf.replace(r#""panda_joint6""#, r#""panda_joint6b""#);
        let err = parse_with(&toml, &renamed).unwrap_err().to_string();
        assert_eq!(
            err,
            r#"config/robots/franka.toml: joints: joint "panda_joint6": no such joint in config/robots/franka.urdf"#
        );
        let bad_link = toml.replace(r#"ee_link = "panda_hand""#, r#"ee_link = "panda_hnd""#);
        let err = parse_with(&bad_link, &urdf).unwrap_err().to_string();
        assert_eq!(
            err,
            r#"config/robots/franka.toml: ee_link "panda_hnd": no such link in config/robots/franka.urdf"#
        );
        let dangling = urdf.replace(
            r#"<parent link="panda_link6"/>"#,
            r#"<parent link="panda_link66"/>"#,
        );
        let err = parse_with(&toml, &dangling).unwrap_err().to_string();
        assert!(
            err.contains(
                r#"config/robots/franka.urdf: joint "panda_joint7": parent link "panda_link66""#
            ),
            "{err}"
        );
        let err = parse_with("joints = 3", &urdf).unwrap_err().to_string();
        assert!(
            err.starts_with("config/robots/franka.toml: declaration:"),
            "{err}"
        );
        let err = parse_with(&toml, "<robot").unwrap_err().to_string();
        assert!(
            err.starts_with("config/robots/franka.urdf: robot:"),
            "{err}"
        );
    }

    #[test]
    fn load_dir_reads_a_new_robot_without_code() {
        let dir = std::env::temp_dir().join(format!("corral-robots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (toml, urdf) = franka_files();
        std::fs::write(
            dir.join("myarm.toml"),
            toml.replace("franka.urdf", "myarm.urdf"),
        )
        .unwrap();
        std::fs::write(dir.join("myarm.urdf"), &urdf).unwrap();
        let loaded = load_dir(&dir).unwrap();
        assert_eq!(loaded.len(), 1);
        assert_eq!(loaded[0].name, "myarm");
        assert!(loaded[0].urdf_file.ends_with("myarm.urdf"));
        register(loaded);
        assert_eq!(find("myarm").unwrap().joints.len(), 7);
        std::fs::write(dir.join("broken.toml"), "base_link = 1").unwrap();
        let err = load_dir(&dir).unwrap_err().to_string();
        assert!(err.contains("broken.toml"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
