//! How an environment is built: which task on which robot, how episodes vary, and what the
//! cameras produce.
//!
//! [`EnvConfig`] is what a worker builds an environment from and what every episode records (as
//! JSON, in `EpisodeMeta::env_config`), so `corral replay` can rebuild the same world. The
//! collection plan's `[task.randomization]` and `[task.cameras]` tables are [`EnvOptions`]
//! written in TOML:
//!
//! ```toml
//! [task.randomization]
//! light_intensity = [0.5, 1.3]
//! distractors = [0, 4]
//!
//! [task.cameras]
//! width = 128
//! height = 96
//! depth = true
//! ```
//!
//! Every draw is a pure function of the episode seed, so the same seed gives the same scene.

use serde::{Deserialize, Serialize};

use crate::SimError;

/// Everything needed to build an environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Task id, one of [`crate::tasks`].
    pub task_id: String,
    /// Embodiment (robot) name; empty = the task's default robot.
    #[serde(default)]
    pub embodiment: String,
    /// Randomisation and cameras.
    #[serde(default)]
    pub options: EnvOptions,
}

impl EnvConfig {
    /// `task_id` on its default robot with default options.
    pub fn new(task_id: &str) -> Self {
        Self {
            task_id: task_id.to_owned(),
            embodiment: String::new(),
            options: EnvOptions::default(),
        }
    }

    /// `task_id` on `embodiment` with default options.
    pub fn on(task_id: &str, embodiment: &str) -> Self {
        Self {
            embodiment: embodiment.to_owned(),
            ..Self::new(task_id)
        }
    }

    /// The canonical JSON form recorded with every episode.
    pub fn to_json(&self) -> String {
        // Serialising plain structs of numbers, strings and bools cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parses the JSON of [`EnvConfig::to_json`] and validates it.
    pub fn from_json(json: &str) -> Result<Self, SimError> {
        let config: Self = serde_json::from_str(json).map_err(|e| SimError::InvalidConfig {
            reason: format!("environment config: {e}"),
        })?;
        config.options.validate()?;
        Ok(config)
    }
}

/// Per-episode variation and camera settings of an environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// What varies from episode to episode.
    pub randomization: Randomization,
    /// What the cameras produce.
    pub cameras: CameraOptions,
}

impl EnvOptions {
    /// Parses options from JSON (the wire's `OpenSession::env_options`); empty = defaults.
    pub fn from_json(json: &str) -> Result<Self, SimError> {
        if json.trim().is_empty() {
            return Ok(Self::default());
        }
        let options: Self = serde_json::from_str(json).map_err(|e| SimError::InvalidConfig {
            reason: format!("environment options: {e}"),
        })?;
        options.validate()?;
        Ok(options)
    }

    /// The JSON form sent to workers.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Checks every range and size; the error names the offending key.
    pub fn validate(&self) -> Result<(), SimError> {
        self.randomization.validate()?;
        self.cameras.validate()
    }
}

/// Per-episode randomisation, drawn from the episode seed. The defaults vary lighting, clutter,
/// object and robot start poses and the camera a little, so a dataset is not collected under one
/// fixed light in a clean workspace; `enabled = false` turns all of it off (every episode of a
/// task then starts from the task's nominal scene, except for the task's own start distribution,
/// e.g. gymnasium's for the cart-pole and the pendulum).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomization {
    /// Master switch.
    pub enabled: bool,
    /// Light intensity factor range `[low, high]` (1 = nominal).
    pub light_intensity: [f64; 2],
    /// Largest change of each light colour channel, as a fraction (0.15 = ±15 %).
    pub light_color_jitter: f64,
    /// Largest tilt of the light direction away from nominal, radians.
    pub light_direction_jitter_rad: f64,
    /// Number of distractor objects on the table, `[low, high]` inclusive (arm tasks).
    pub distractors: [u32; 2],
    /// Largest offset of each task object's initial position from nominal in x and y, metres.
    pub object_position_m: f64,
    /// Largest offset of each robot joint's initial position from its home position, rad or m.
    pub robot_joint_noise: f64,
    /// Largest offset of each camera's position, metres.
    pub camera_jitter_m: f64,
    /// Largest rotation of each camera away from its nominal orientation, radians.
    pub camera_jitter_rad: f64,
}

impl Default for Randomization {
    fn default() -> Self {
        Self {
            enabled: true,
            light_intensity: [0.6, 1.2],
            light_color_jitter: 0.15,
            light_direction_jitter_rad: 0.3,
            distractors: [0, 3],
            object_position_m: 0.05,
            robot_joint_noise: 0.05,
            camera_jitter_m: 0.01,
            camera_jitter_rad: 0.02,
        }
    }
}

impl Randomization {
    /// No variation at all.
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks every range; the error names the offending key.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, why: String| {
            Err(SimError::InvalidConfig {
                reason: format!("randomization.{key}: {why}"),
            })
        };
        let [lo, hi] = self.light_intensity;
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi) {
            return bad(
                "light_intensity",
                format!("[{lo}, {hi}] must be finite with 0 ≤ low ≤ high"),
            );
        }
        let [dlo, dhi] = self.distractors;
        if dlo > dhi || dhi > MAX_DISTRACTORS {
            return bad(
                "distractors",
                format!("[{dlo}, {dhi}] must have low ≤ high ≤ {MAX_DISTRACTORS}"),
            );
        }
        for (key, value, max) in [
            ("light_color_jitter", self.light_color_jitter, 1.0),
            (
                "light_direction_jitter_rad",
                self.light_direction_jitter_rad,
                std::f64::consts::FRAC_PI_2,
            ),
            ("object_position_m", self.object_position_m, 0.5),
            ("robot_joint_noise", self.robot_joint_noise, 0.5),
            ("camera_jitter_m", self.camera_jitter_m, 0.2),
            ("camera_jitter_rad", self.camera_jitter_rad, 0.5),
        ] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return bad(key, format!("{value} must be in [0, {max}]"));
            }
        }
        Ok(())
    }
}

/// Most distractor objects a scene may hold.
pub const MAX_DISTRACTORS: u32 = 8;

/// What every camera of an environment produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraOptions {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Also render a depth frame per camera (16-bit PNG, millimetres), named `<camera>/depth`.
    pub depth: bool,
}

impl Default for CameraOptions {
    fn default() -> Self {
        Self {
            width: 96,
            height: 96,
            depth: false,
        }
    }
}

impl CameraOptions {
    /// Smallest and largest frame side, pixels.
    pub const SIZE_RANGE: std::ops::RangeInclusive<u32> = 16..=1024;

    /// Checks the frame size.
    pub fn validate(&self) -> Result<(), SimError> {
        for (key, v) in [("width", self.width), ("height", self.height)] {
            if !Self::SIZE_RANGE.contains(&v) {
                return Err(SimError::InvalidConfig {
                    reason: format!(
                        "cameras.{key}: {v} px is outside {}..={}",
                        Self::SIZE_RANGE.start(),
                        Self::SIZE_RANGE.end()
                    ),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_json() {
        let config = EnvConfig::on("reach", "franka");
        config.options.validate().unwrap();
        let back = EnvConfig::from_json(&config.to_json()).unwrap();
        assert_eq!(back, config);
        assert_eq!(EnvOptions::from_json("").unwrap(), EnvOptions::default());
    }

    #[test]
    fn partial_tables_fill_in_defaults() {
        let o = EnvOptions::from_json(r#"{"randomization": {"distractors": [1, 2]}}"#).unwrap();
        assert_eq!(o.randomization.distractors, [1, 2]);
        assert_eq!(
            o.randomization.light_intensity,
            Randomization::default().light_intensity
        );
        assert_eq!(o.cameras, CameraOptions::default());
    }

    #[test]
    fn bad_values_are_refused_with_the_key() {
        for (json, key) in [
            (
                r#"{"randomization": {"light_intensity": [1.2, 0.5]}}"#,
                "light_intensity",
            ),
            (
                r#"{"randomization": {"distractors": [0, 99]}}"#,
                "distractors",
            ),
            (
                r#"{"randomization": {"camera_jitter_m": -1.0}}"#,
                "camera_jitter_m",
            ),
            (r#"{"cameras": {"width": 4}}"#, "cameras.width"),
            (r#"{"randomization": {"lighting": true}}"#, "lighting"),
        ] {
            let err = EnvOptions::from_json(json).unwrap_err().to_string();
            assert!(err.contains(key), "{json}: {err}");
        }
    }
}
