//! Human input → actions, for any action space. Pure: no I/O, no clock of its own (every call
//! takes `now`), no async.
//!
//! A [`Mapping`] (parsed from `config/teleop.toml`, embedded in the binary, optionally layered
//! with a file of the same shape) says which key and gamepad input drives which axis or gives
//! which command, per action-space kind with a section per embodiment on top, and how motion
//! feels. A [`Mapper`] applies it to one session's action space:
//!
//! - **Speeds in physical units.** A held key (or a fully deflected stick) asks for full speed:
//!   `translation_m_s`, `rotation_rad_s` (end-effector deltas: per control tick the delta is
//!   speed × `1 / control_rate_hz`), `joint_speed` (joint positions: the jogged joint's target
//!   moves by speed × tick), `effort_fraction` of the effort limit (joint efforts).
//! - **Smoothing and rate limit.** Each axis's command (a fraction of full speed, -1..1)
//!   follows its target through a first-order filter with time constant `smoothing_s`, and
//!   changes by at most `tick / ramp_s` per tick.
//! - **Dead-man.** An axis nothing drives stops at once (no smoothing tail): with nothing held,
//!   end-effector deltas are zero, joint-position targets hold where they are, efforts are
//!   zero, and a discrete space gets its neutral (below).
//! - **Clipping.** Every action leaves clipped to the space's bounds ([`clip`]);
//!   [`Mapper::clipped`] says whether the last one had to be.
//! - **Joint jog.** Joint-position targets start from the measured joints
//!   ([`Mapper::reset`]), move only while a joint is jogged, never run more than
//!   `joint_max_lead` ahead of the measured joint, and hold when released.
//! - **Gripper.** A toggle, open at every [`Mapper::reset`], kept across motion.
//! - **Discrete neutral.** With neither or both directions held, an odd `n` gets the middle
//!   choice (no push); an even `n` alternates between the two middle choices tick by tick
//!   (for the cart-pole, -10 N and +10 N: zero net push over any two ticks).
//!
//! **Key holds without release events.** Browsers and terminals speaking the kitty keyboard
//! protocol report key releases; plain terminals (SSH) report only presses and the keyboard's
//! auto-repeat. There ([`Mapper::set_release_events`]`(false)`) a key counts as held until
//! `hold_first_s` (0.55 s) after its first press, which covers the usual repeat delay; once it
//! has auto-repeated, until `hold_repeat_factor` (2.5) observed repeat intervals after its last
//! repeat, clamped to `[hold_min_s, hold_max_s]` (0.1..0.55 s). So a released key stops within
//! about 80–100 ms at a 30 Hz repeat rate, and within 0.55 s after a single tap. Terminals
//! repeat only the last key pressed: holding two keys at once moves both only until the first
//! one's window ends (use the browser, a kitty-protocol terminal or a gamepad for combined
//! motions).
//!
//! ```
//! use std::time::{Duration, Instant};
//! use corral_teleop::input::{Mapper, Mapping};
//! use corral_wire::record::{ActionKind, ActionSpace, RobotState};
//! use corral_wire::teleop_to_worker::ActionPayload;
//!
//! let space = ActionSpace {
//!     kind: ActionKind::JointEfforts,
//!     low: vec![-2.0],
//!     high: vec![2.0],
//!     names: vec!["hinge".into()],
//! };
//! let mut mapper = Mapper::new(&Mapping::builtin(), "pendulum", &space, 20.0).unwrap();
//! let t0 = Instant::now();
//! mapper.key("a", true, t0);
//! let mut torque = 0.0;
//! for k in 0..20 {
//!     if let ActionPayload::JointEfforts(u) = mapper.action(t0 + Duration::from_millis(50 * k)) {
//!         torque = u[0];
//!     }
//! }
//! assert!((torque - 2.0).abs() < 1e-6, "full counter-clockwise torque, got {torque}");
//! mapper.key("a", false, t0 + Duration::from_secs(1));
//! assert_eq!(mapper.action(t0 + Duration::from_secs(1)), ActionPayload::JointEfforts(vec![0.0]));
//! ```

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use corral_wire::record::{ActionKind, ActionSpace, RobotState};
use corral_wire::teleop_to_worker::ActionPayload;
use serde::Deserialize;

use crate::TeleopError;

/// Where the built-in mapping lives in the source tree (named in errors).
pub const BUILTIN_ORIGIN: &str = "config/teleop.toml";

/// The built-in mapping's text.
pub const BUILTIN_TOML: &str = include_str!("../../../config/teleop.toml");

/// Episode commands (and the gripper toggle) that inputs can give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UiCommand {
    /// Start the next episode.
    Start,
    /// Throw the running take away and record it again.
    Discard,
    /// End the take now (the simulator's verdict) and go on.
    Next,
    /// Stop sending motion and do not start episodes automatically (again: resume).
    Pause,
    /// End the session and exit.
    Quit,
    /// Open / close the gripper. [`Mapper::key`] and [`Mapper::pad`] have already toggled it
    /// when they return this; a UI button should call [`Mapper::toggle_gripper`].
    ToggleGripper,
}

impl UiCommand {
    /// The command's name in the mapping file.
    pub fn name(self) -> &'static str {
        match self {
            UiCommand::Start => "start",
            UiCommand::Discard => "discard",
            UiCommand::Next => "next",
            UiCommand::Pause => "pause",
            UiCommand::Quit => "quit",
            UiCommand::ToggleGripper => "gripper",
        }
    }

    fn parse(s: &str) -> Option<UiCommand> {
        [
            UiCommand::Start,
            UiCommand::Discard,
            UiCommand::Next,
            UiCommand::Pause,
            UiCommand::Quit,
            UiCommand::ToggleGripper,
        ]
        .into_iter()
        .find(|c| c.name() == s)
    }
}

/// Gamepad buttons, each a bit of [`PadState::buttons`] ([`PadButton::bit`]). Named by
/// position: `South` is A on an Xbox pad, cross on a PlayStation pad.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PadButton {
    /// Bottom face button (Xbox A).
    South,
    /// Right face button (Xbox B).
    East,
    /// Top face button (Xbox Y).
    North,
    /// Left face button (Xbox X).
    West,
    /// Left shoulder button.
    LeftBumper,
    /// Right shoulder button.
    RightBumper,
    /// Select / back / view.
    Select,
    /// Start / menu.
    Start,
    /// The logo button.
    Mode,
    /// Left stick pressed.
    LeftStick,
    /// Right stick pressed.
    RightStick,
    /// D-pad up.
    DPadUp,
    /// D-pad down.
    DPadDown,
    /// D-pad left.
    DPadLeft,
    /// D-pad right.
    DPadRight,
}

impl PadButton {
    /// Every button, in bit order.
    pub const ALL: [PadButton; 15] = [
        PadButton::South,
        PadButton::East,
        PadButton::North,
        PadButton::West,
        PadButton::LeftBumper,
        PadButton::RightBumper,
        PadButton::Select,
        PadButton::Start,
        PadButton::Mode,
        PadButton::LeftStick,
        PadButton::RightStick,
        PadButton::DPadUp,
        PadButton::DPadDown,
        PadButton::DPadLeft,
        PadButton::DPadRight,
    ];

    /// This button's bit in [`PadState::buttons`].
    pub fn bit(self) -> u32 {
        1 << (self as u32)
    }

    /// The button's name in the mapping file.
    pub fn name(self) -> &'static str {
        match self {
            PadButton::South => "south",
            PadButton::East => "east",
            PadButton::North => "north",
            PadButton::West => "west",
            PadButton::LeftBumper => "left_bumper",
            PadButton::RightBumper => "right_bumper",
            PadButton::Select => "select",
            PadButton::Start => "start",
            PadButton::Mode => "mode",
            PadButton::LeftStick => "left_stick",
            PadButton::RightStick => "right_stick",
            PadButton::DPadUp => "dpad_up",
            PadButton::DPadDown => "dpad_down",
            PadButton::DPadLeft => "dpad_left",
            PadButton::DPadRight => "dpad_right",
        }
    }

    /// The button of the W3C "standard" gamepad layout's button `index` (what the browser
    /// Gamepad API reports); triggers (6, 7) are axes here and give `None`.
    pub fn from_standard_index(index: usize) -> Option<PadButton> {
        Some(match index {
            0 => PadButton::South,
            1 => PadButton::East,
            2 => PadButton::West,
            3 => PadButton::North,
            4 => PadButton::LeftBumper,
            5 => PadButton::RightBumper,
            8 => PadButton::Select,
            9 => PadButton::Start,
            10 => PadButton::LeftStick,
            11 => PadButton::RightStick,
            12 => PadButton::DPadUp,
            13 => PadButton::DPadDown,
            14 => PadButton::DPadLeft,
            15 => PadButton::DPadRight,
            16 => PadButton::Mode,
            _ => return None,
        })
    }
}

/// Index of each analog input in [`PadState::axes`].
pub mod pad_axis {
    /// Left stick, -1 (left) .. 1 (right).
    pub const LEFT_X: usize = 0;
    /// Left stick, -1 (down) .. 1 (up).
    pub const LEFT_Y: usize = 1;
    /// Right stick, -1 (left) .. 1 (right).
    pub const RIGHT_X: usize = 2;
    /// Right stick, -1 (down) .. 1 (up).
    pub const RIGHT_Y: usize = 3;
    /// Left trigger, 0 (released) .. 1 (pulled).
    pub const LEFT_TRIGGER: usize = 4;
    /// Right trigger, 0 (released) .. 1 (pulled).
    pub const RIGHT_TRIGGER: usize = 5;
    /// Names in the mapping file, by index.
    pub const NAMES: [&str; 6] = [
        "left_x",
        "left_y",
        "right_x",
        "right_y",
        "left_trigger",
        "right_trigger",
    ];
}

/// One gamepad's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PadState {
    /// Left x, left y, right x, right y (sticks, -1..1, +1 = right / up: the browser's Gamepad
    /// API reports y the other way round, negate it), left trigger, right trigger (0..1). See
    /// [`pad_axis`].
    pub axes: [f64; 6],
    /// One bit per [`PadButton`] held.
    pub buttons: u32,
}

impl PadState {
    /// Whether `button` is held.
    pub fn pressed(&self, button: PadButton) -> bool {
        self.buttons & button.bit() != 0
    }
}

/// The canonical key name of a browser `KeyboardEvent.code` (layout-independent: the key at
/// the position of Q on a US keyboard is "q" everywhere), `None` for keys the mapping cannot
/// name (modifiers, media keys …).
pub fn key_from_browser_code(code: &str) -> Option<String> {
    if let Some(c) = code.strip_prefix("Key")
        && c.len() == 1
        && c.as_bytes()[0].is_ascii_uppercase()
    {
        return Some(c.to_ascii_lowercase());
    }
    for prefix in ["Digit", "Numpad"] {
        if let Some(d) = code.strip_prefix(prefix)
            && d.len() == 1
            && d.as_bytes()[0].is_ascii_digit()
        {
            return Some(d.to_owned());
        }
    }
    if let Some(n) = code.strip_prefix('F')
        && let Ok(n) = n.parse::<u8>()
        && (1..=12).contains(&n)
    {
        return Some(format!("f{n}"));
    }
    let name = match code {
        "ArrowUp" => "up",
        "ArrowDown" => "down",
        "ArrowLeft" => "left",
        "ArrowRight" => "right",
        "PageUp" => "pageup",
        "PageDown" => "pagedown",
        "Home" => "home",
        "End" => "end",
        "Insert" => "insert",
        "Delete" => "delete",
        "Space" => "space",
        "Enter" | "NumpadEnter" => "enter",
        "Tab" => "tab",
        "Backspace" => "backspace",
        "Escape" => "esc",
        "BracketLeft" => "[",
        "BracketRight" => "]",
        "Comma" | "NumpadComma" => ",",
        "Period" | "NumpadDecimal" => ".",
        "Minus" | "NumpadSubtract" => "-",
        "Equal" | "NumpadEqual" => "=",
        "Semicolon" => ";",
        "Quote" => "'",
        "Slash" | "NumpadDivide" => "/",
        "Backslash" => "\\",
        "Backquote" => "`",
        _ => return None,
    };
    Some(name.to_owned())
}

/// Whether `name` is a canonical key name (see the module docs of `config/teleop.toml`).
pub fn is_key_name(name: &str) -> bool {
    const NAMED: [&str; 26] = [
        "up",
        "down",
        "left",
        "right",
        "pageup",
        "pagedown",
        "home",
        "end",
        "insert",
        "delete",
        "space",
        "enter",
        "tab",
        "backspace",
        "esc",
        "[",
        "]",
        ",",
        ".",
        "-",
        "=",
        ";",
        "'",
        "/",
        "\\",
        "`",
    ];
    let single = name.len() == 1 && {
        let c = name.as_bytes()[0];
        c.is_ascii_lowercase() || c.is_ascii_digit()
    };
    let function = name
        .strip_prefix('f')
        .and_then(|n| n.parse::<u8>().ok())
        .is_some_and(|n| (1..=12).contains(&n) && name.len() <= 3 && !name[1..].starts_with('0'));
    single || function || NAMED.contains(&name)
}

/// Clips `payload` to `space`'s bounds in place: continuous values into `[low, high]`
/// (a non-finite value becomes the bound nearest 0), a discrete choice into `0..n`, an
/// end-effector gripper value dropped where the space has none. Returns whether anything
/// changed. A payload of another kind than the space's, or of another size, is left alone
/// (the worker rejects it).
pub fn clip(space: &ActionSpace, payload: &mut ActionPayload) -> bool {
    let clamp = |v: &mut f64, i: usize| -> bool {
        let (Some(&lo), Some(&hi)) = (space.low.get(i), space.high.get(i)) else {
            return false;
        };
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return false;
        }
        let new = if v.is_finite() {
            v.clamp(lo, hi)
        } else {
            0.0_f64.clamp(lo, hi)
        };
        let changed = new.to_bits() != v.to_bits();
        *v = new;
        changed
    };
    match (space.kind, payload) {
        (ActionKind::Discrete { n }, ActionPayload::Discrete(v)) if *v >= n && n > 0 => {
            *v = n - 1;
            true
        }
        (ActionKind::Discrete { .. }, ActionPayload::Discrete(_)) => false,
        (ActionKind::JointPositions, ActionPayload::JointPositions(v))
        | (ActionKind::JointEfforts, ActionPayload::JointEfforts(v)) => {
            if v.len() != space.low.len() {
                return false;
            }
            let mut any = false;
            for (i, x) in v.iter_mut().enumerate() {
                any |= clamp(x, i);
            }
            any
        }
        (ActionKind::Gripper, ActionPayload::Gripper(g)) => clamp(g, 0),
        (
            ActionKind::EndEffectorDelta,
            ActionPayload::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            },
        ) => {
            let mut any = false;
            for (i, x) in translation
                .iter_mut()
                .chain(rotation.iter_mut())
                .enumerate()
            {
                any |= clamp(x, i);
            }
            if space.low.len() > 6 {
                if let Some(g) = gripper {
                    any |= clamp(g, 6);
                }
            } else if gripper.is_some() {
                *gripper = None;
                any = true;
            }
            any
        }
        _ => false,
    }
}

// ---------------------------------------------------------------------------------------------
// The mapping file.

/// How motion feels: smoothing, rate limit, deadzone and key-hold timing (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feel {
    /// First-order filter time constant, seconds (0 = none).
    pub smoothing_s: f64,
    /// Shortest time from rest to full speed, seconds.
    pub ramp_s: f64,
    /// Gamepad deadzone, 0..1 of the travel.
    pub deadzone: f64,
    /// Hold window after a first press without release events, seconds.
    pub hold_first_s: f64,
    /// Hold window after a repeat, in observed repeat intervals.
    pub hold_repeat_factor: f64,
    /// Shortest hold window after a repeat, seconds.
    pub hold_min_s: f64,
    /// Longest hold window after a repeat, seconds.
    pub hold_max_s: f64,
}

/// Full speeds of one embodiment and action space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speeds {
    /// End-effector translation, m/s.
    pub translation_m_s: f64,
    /// End-effector rotation, rad/s.
    pub rotation_rad_s: f64,
    /// Joint jog, rad/s (m/s for prismatic joints).
    pub joint_speed: f64,
    /// Largest lead of a jog target over the measured joint, rad (or m).
    pub joint_max_lead: f64,
    /// Effort as a fraction of the effort limit.
    pub effort_fraction: f64,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    feel: RawFeel,
    #[serde(default)]
    episode: RawBindings,
    #[serde(default)]
    kinds: BTreeMap<String, RawSection>,
    #[serde(default)]
    embodiments: BTreeMap<String, BTreeMap<String, RawSection>>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFeel {
    smoothing_s: Option<f64>,
    ramp_s: Option<f64>,
    deadzone: Option<f64>,
    hold_first_s: Option<f64>,
    hold_repeat_factor: Option<f64>,
    hold_min_s: Option<f64>,
    hold_max_s: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBindings {
    #[serde(default)]
    keys: BTreeMap<String, String>,
    #[serde(default)]
    pad: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSection {
    translation_m_s: Option<f64>,
    rotation_rad_s: Option<f64>,
    joint_speed: Option<f64>,
    joint_max_lead: Option<f64>,
    effort_fraction: Option<f64>,
    smoothing_s: Option<f64>,
    ramp_s: Option<f64>,
    deadzone: Option<f64>,
    #[serde(default)]
    keys: BTreeMap<String, String>,
    #[serde(default)]
    pad: BTreeMap<String, String>,
    #[serde(default)]
    labels: BTreeMap<String, String>,
}

fn or<T: Clone>(top: &Option<T>, base: &Option<T>) -> Option<T> {
    top.clone().or_else(|| base.clone())
}

fn merged_map(
    base: &BTreeMap<String, String>,
    top: &BTreeMap<String, String>,
) -> BTreeMap<String, String> {
    let mut out = base.clone();
    out.extend(top.iter().map(|(k, v)| (k.clone(), v.clone())));
    out
}

impl RawSection {
    fn layered(&self, top: &RawSection) -> RawSection {
        RawSection {
            translation_m_s: or(&top.translation_m_s, &self.translation_m_s),
            rotation_rad_s: or(&top.rotation_rad_s, &self.rotation_rad_s),
            joint_speed: or(&top.joint_speed, &self.joint_speed),
            joint_max_lead: or(&top.joint_max_lead, &self.joint_max_lead),
            effort_fraction: or(&top.effort_fraction, &self.effort_fraction),
            smoothing_s: or(&top.smoothing_s, &self.smoothing_s),
            ramp_s: or(&top.ramp_s, &self.ramp_s),
            deadzone: or(&top.deadzone, &self.deadzone),
            keys: merged_map(&self.keys, &top.keys),
            pad: merged_map(&self.pad, &top.pad),
            labels: merged_map(&self.labels, &top.labels),
        }
    }
}

impl RawFile {
    fn layered(&self, top: &RawFile) -> RawFile {
        let f = &self.feel;
        let t = &top.feel;
        let mut kinds = self.kinds.clone();
        for (k, s) in &top.kinds {
            let base = kinds.remove(k).unwrap_or_default();
            kinds.insert(k.clone(), base.layered(s));
        }
        let mut embodiments = self.embodiments.clone();
        for (e, spaces) in &top.embodiments {
            let entry = embodiments.entry(e.clone()).or_default();
            for (k, s) in spaces {
                let base = entry.remove(k).unwrap_or_default();
                entry.insert(k.clone(), base.layered(s));
            }
        }
        RawFile {
            feel: RawFeel {
                smoothing_s: or(&t.smoothing_s, &f.smoothing_s),
                ramp_s: or(&t.ramp_s, &f.ramp_s),
                deadzone: or(&t.deadzone, &f.deadzone),
                hold_first_s: or(&t.hold_first_s, &f.hold_first_s),
                hold_repeat_factor: or(&t.hold_repeat_factor, &f.hold_repeat_factor),
                hold_min_s: or(&t.hold_min_s, &f.hold_min_s),
                hold_max_s: or(&t.hold_max_s, &f.hold_max_s),
            },
            episode: RawBindings {
                keys: merged_map(&self.episode.keys, &top.episode.keys),
                pad: merged_map(&self.episode.pad, &top.episode.pad),
            },
            kinds,
            embodiments,
        }
    }
}

/// An action-space kind as the mapping file names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
enum Kind {
    EndEffectorDelta,
    JointPositions,
    JointEfforts,
    Discrete,
    Gripper,
}

impl Kind {
    const ALL: [Kind; 5] = [
        Kind::EndEffectorDelta,
        Kind::JointPositions,
        Kind::JointEfforts,
        Kind::Discrete,
        Kind::Gripper,
    ];

    fn name(self) -> &'static str {
        match self {
            Kind::EndEffectorDelta => "end_effector_delta",
            Kind::JointPositions => "joint_positions",
            Kind::JointEfforts => "joint_efforts",
            Kind::Discrete => "discrete",
            Kind::Gripper => "gripper",
        }
    }

    fn parse(s: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == s)
    }

    fn of(kind: ActionKind) -> Kind {
        match kind {
            ActionKind::EndEffectorDelta => Kind::EndEffectorDelta,
            ActionKind::JointPositions => Kind::JointPositions,
            ActionKind::JointEfforts => Kind::JointEfforts,
            ActionKind::Discrete { .. } => Kind::Discrete,
            ActionKind::Gripper => Kind::Gripper,
        }
    }
}

const EE_AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];
/// Most joints a binding can name (`j1` .. `j16`, `select1` .. `select16`).
const MAX_JOINTS: usize = 16;

/// What a motion binding moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Axis {
    /// End-effector axis `x y z rx ry rz` (index).
    Ee(usize),
    /// Joint (0-based).
    Joint(usize),
    /// The selected joint.
    Selected,
    /// Discrete push.
    Push,
}

impl Axis {
    fn token(self) -> String {
        match self {
            Axis::Ee(i) => EE_AXES[i].to_owned(),
            Axis::Joint(j) => format!("j{}", j + 1),
            Axis::Selected => "j".to_owned(),
            Axis::Push => "push".to_owned(),
        }
    }

    fn fits(self, kind: Kind) -> bool {
        match self {
            Axis::Ee(_) => kind == Kind::EndEffectorDelta,
            Axis::Joint(_) | Axis::Selected => {
                matches!(kind, Kind::JointPositions | Kind::JointEfforts)
            }
            Axis::Push => kind == Kind::Discrete,
        }
    }
}

/// What a binding does.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    /// Drive an axis; `sign` ±1.
    Motion { axis: Axis, sign: f64 },
    /// An episode command or the gripper toggle.
    Ui(UiCommand),
    /// Select the next / previous joint (`+1` / `-1`).
    SelectStep(i32),
    /// Select joint (0-based).
    Select(usize),
}

impl Target {
    fn parse(s: &str) -> Result<Option<Target>, String> {
        if s == "none" {
            return Ok(None);
        }
        if let Some(c) = UiCommand::parse(s) {
            return Ok(Some(Target::Ui(c)));
        }
        match s {
            "select+" => return Ok(Some(Target::SelectStep(1))),
            "select-" => return Ok(Some(Target::SelectStep(-1))),
            _ => {}
        }
        if let Some(n) = s.strip_prefix("select") {
            return match n.parse::<usize>() {
                Ok(n) if (1..=MAX_JOINTS).contains(&n) => Ok(Some(Target::Select(n - 1))),
                _ => Err(format!("`{s}`: joints are select1 .. select{MAX_JOINTS}")),
            };
        }
        let (sign, axis) = match s.split_at_checked(1) {
            Some(("+", a)) => (1.0, a),
            Some(("-", a)) => (-1.0, a),
            _ => {
                return Err(format!(
                    "unknown target `{s}` (expected +AXIS, -AXIS, none, start, discard, next, \
                     pause, quit, gripper, select+, select- or selectN)"
                ));
            }
        };
        let axis = if let Some(i) = EE_AXES.iter().position(|a| *a == axis) {
            Axis::Ee(i)
        } else if axis == "j" {
            Axis::Selected
        } else if axis == "push" {
            Axis::Push
        } else if let Some(n) = axis.strip_prefix('j') {
            match n.parse::<usize>() {
                Ok(n) if (1..=MAX_JOINTS).contains(&n) => Axis::Joint(n - 1),
                _ => return Err(format!("`{s}`: joints are j1 .. j{MAX_JOINTS}")),
            }
        } else {
            return Err(format!(
                "unknown axis `{axis}` in `{s}` (expected x, y, z, rx, ry, rz, j, j1 .. \
                 j{MAX_JOINTS} or push)"
            ));
        };
        Ok(Some(Target::Motion { axis, sign }))
    }
}

/// A gamepad input a binding can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum PadInput {
    /// Index into [`PadState::axes`].
    Axis(usize),
    /// Bit index of a [`PadButton`].
    Button(usize),
}

impl PadInput {
    fn parse(s: &str) -> Option<PadInput> {
        if let Some(i) = pad_axis::NAMES.iter().position(|n| *n == s) {
            return Some(PadInput::Axis(i));
        }
        PadButton::ALL
            .iter()
            .position(|b| b.name() == s)
            .map(PadInput::Button)
    }

    fn name(self) -> &'static str {
        match self {
            PadInput::Axis(i) => pad_axis::NAMES[i],
            PadInput::Button(i) => PadButton::ALL[i].name(),
        }
    }
}

/// One section (kind defaults, or those with an embodiment's entries on top), checked.
#[derive(Debug, Clone, PartialEq)]
struct Section {
    speeds: Speeds,
    feel: Feel,
    keys: BTreeMap<String, Target>,
    pad: BTreeMap<PadInput, Target>,
    labels: BTreeMap<String, String>,
}

/// Keyboard and gamepad bindings per action-space kind and embodiment, speeds and feel:
/// `config/teleop.toml` ([`Mapping::builtin`]) or a file of the same shape.
#[derive(Debug, Clone)]
pub struct Mapping {
    origin: String,
    raw: RawFile,
    /// Per (embodiment or "" for the kind default, kind): the resolved section.
    sections: BTreeMap<(String, Kind), Section>,
}

fn err(origin: &str, key: &str, reason: impl std::fmt::Display) -> TeleopError {
    TeleopError::Protocol(format!("{origin}: {key}: {reason}"))
}

impl Mapping {
    /// The built-in mapping (`config/teleop.toml`, embedded at build time).
    pub fn builtin() -> Mapping {
        match Mapping::from_toml(BUILTIN_TOML, BUILTIN_ORIGIN) {
            Ok(m) => m,
            // The embedded file is checked by this module's tests; a broken one cannot ship.
            Err(e) => unreachable!("the built-in {BUILTIN_ORIGIN} is invalid: {e}"),
        }
    }

    /// A complete mapping from `text`; `origin` (a file name) names it in errors, which also
    /// name the offending key, e.g. `teleop.toml: kinds.discrete.keys."x": unknown target …`.
    pub fn from_toml(text: &str, origin: &str) -> Result<Mapping, TeleopError> {
        let raw = parse_raw(text, origin)?;
        Mapping::resolve(raw, origin)
    }

    /// This mapping with `text` (same shape, every entry optional) layered on top: its values
    /// and bindings replace these one by one (`"none"` removes a binding).
    pub fn overlay(&self, text: &str, origin: &str) -> Result<Mapping, TeleopError> {
        let top = parse_raw(text, origin)?;
        Mapping::resolve(self.raw.layered(&top), origin)
    }

    /// Where the mapping came from (the last file layered).
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Whether the mapping has a section of its own for `embodiment` with `kind`
    /// (otherwise the kind's defaults apply).
    pub fn covers(&self, embodiment: &str, kind: ActionKind) -> bool {
        self.sections
            .contains_key(&(embodiment.to_owned(), Kind::of(kind)))
    }

    /// The embodiments with a section of their own.
    pub fn embodiments(&self) -> Vec<String> {
        self.raw.embodiments.keys().cloned().collect()
    }

    fn section(&self, embodiment: &str, kind: ActionKind) -> Option<&Section> {
        let kind = Kind::of(kind);
        self.sections
            .get(&(embodiment.to_owned(), kind))
            .or_else(|| self.sections.get(&(String::new(), kind)))
    }

    fn resolve(raw: RawFile, origin: &str) -> Result<Mapping, TeleopError> {
        let feel = resolve_feel(&raw.feel, origin)?;
        let mut episode_keys = BTreeMap::new();
        for (key, target) in &raw.episode.keys {
            let path = format!("episode.keys.{key:?}");
            check_key_name(origin, &path, key)?;
            match Target::parse(target).map_err(|r| err(origin, &path, r))? {
                Some(t @ Target::Ui(_)) => {
                    episode_keys.insert(key.clone(), t);
                }
                None => {}
                Some(_) => return Err(err(origin, &path, "only commands belong in [episode]")),
            }
        }
        let mut episode_pad = BTreeMap::new();
        for (input, target) in &raw.episode.pad {
            let path = format!("episode.pad.{input}");
            let pin = parse_pad_input(origin, &path, input)?;
            match Target::parse(target).map_err(|r| err(origin, &path, r))? {
                Some(t @ Target::Ui(_)) if matches!(pin, PadInput::Button(_)) => {
                    episode_pad.insert(pin, t);
                }
                None => {}
                Some(_) => {
                    return Err(err(
                        origin,
                        &path,
                        "only commands on buttons belong in [episode]",
                    ));
                }
            }
        }
        for name in raw.kinds.keys() {
            if Kind::parse(name).is_none() {
                return Err(err(
                    origin,
                    &format!("kinds.{name}"),
                    "unknown action space kind (expected end_effector_delta, joint_positions, \
                     joint_efforts, discrete or gripper)",
                ));
            }
        }
        let mut sections = BTreeMap::new();
        for kind in Kind::ALL {
            let base = raw.kinds.get(kind.name()).cloned().unwrap_or_default();
            let s = resolve_section(
                &base,
                kind,
                &format!("kinds.{}", kind.name()),
                origin,
                &feel,
                &episode_keys,
                &episode_pad,
            )?;
            sections.insert((String::new(), kind), s);
        }
        for (embodiment, spaces) in &raw.embodiments {
            for (kind_name, section) in spaces {
                let path = format!("embodiments.{embodiment}.{kind_name}");
                let kind = Kind::parse(kind_name).ok_or_else(|| {
                    err(
                        origin,
                        &path,
                        "unknown action space kind (expected end_effector_delta, \
                         joint_positions, joint_efforts, discrete or gripper)",
                    )
                })?;
                let base = raw.kinds.get(kind.name()).cloned().unwrap_or_default();
                let s = resolve_section(
                    &base.layered(section),
                    kind,
                    &path,
                    origin,
                    &feel,
                    &episode_keys,
                    &episode_pad,
                )?;
                sections.insert((embodiment.clone(), kind), s);
            }
        }
        Ok(Mapping {
            origin: origin.to_owned(),
            raw,
            sections,
        })
    }
}

fn parse_raw(text: &str, origin: &str) -> Result<RawFile, TeleopError> {
    toml::from_str(text).map_err(|e| TeleopError::Protocol(format!("{origin}: {e}")))
}

fn check_key_name(origin: &str, path: &str, key: &str) -> Result<(), TeleopError> {
    if is_key_name(key) {
        Ok(())
    } else {
        Err(err(
            origin,
            path,
            format!(
                "unknown key name {key:?} (expected a..z, 0..9, f1..f12, up, down, left, right, pageup, pagedown, home, end, insert, delete, space, enter, tab, backspace, esc or one of [ ] , . - = ; ' / \\ `)"
            ),
        ))
    }
}

fn parse_pad_input(origin: &str, path: &str, name: &str) -> Result<PadInput, TeleopError> {
    PadInput::parse(name).ok_or_else(|| {
        let mut names: Vec<&str> = pad_axis::NAMES.to_vec();
        names.extend(PadButton::ALL.iter().map(|b| b.name()));
        err(
            origin,
            path,
            format!(
                "unknown gamepad input (expected one of {})",
                names.join(", ")
            ),
        )
    })
}

fn number(
    origin: &str,
    path: &str,
    value: Option<f64>,
    default: Option<f64>,
    ok: impl Fn(f64) -> bool,
    expect: &str,
) -> Result<f64, TeleopError> {
    let v = value
        .or(default)
        .ok_or_else(|| err(origin, path, "missing"))?;
    if v.is_finite() && ok(v) {
        Ok(v)
    } else {
        Err(err(origin, path, format!("{v} is not {expect}")))
    }
}

fn resolve_feel(raw: &RawFeel, origin: &str) -> Result<Feel, TeleopError> {
    let nonneg = |v: f64| v >= 0.0;
    let pos = |v: f64| v > 0.0;
    let f = Feel {
        smoothing_s: number(
            origin,
            "feel.smoothing_s",
            raw.smoothing_s,
            None,
            nonneg,
            "≥ 0",
        )?,
        ramp_s: number(origin, "feel.ramp_s", raw.ramp_s, None, pos, "> 0")?,
        deadzone: number(
            origin,
            "feel.deadzone",
            raw.deadzone,
            None,
            |v| (0.0..1.0).contains(&v),
            "in [0, 1)",
        )?,
        hold_first_s: number(
            origin,
            "feel.hold_first_s",
            raw.hold_first_s,
            None,
            pos,
            "> 0",
        )?,
        hold_repeat_factor: number(
            origin,
            "feel.hold_repeat_factor",
            raw.hold_repeat_factor,
            None,
            |v| v >= 1.0,
            "≥ 1",
        )?,
        hold_min_s: number(origin, "feel.hold_min_s", raw.hold_min_s, None, pos, "> 0")?,
        hold_max_s: number(origin, "feel.hold_max_s", raw.hold_max_s, None, pos, "> 0")?,
    };
    if f.hold_min_s > f.hold_max_s {
        return Err(err(
            origin,
            "feel.hold_min_s",
            format!(
                "{} is above feel.hold_max_s = {}",
                f.hold_min_s, f.hold_max_s
            ),
        ));
    }
    Ok(f)
}

fn resolve_section(
    raw: &RawSection,
    kind: Kind,
    path: &str,
    origin: &str,
    feel: &Feel,
    episode_keys: &BTreeMap<String, Target>,
    episode_pad: &BTreeMap<PadInput, Target>,
) -> Result<Section, TeleopError> {
    let pos = |v: f64| v > 0.0;
    let p = |k: &str| format!("{path}.{k}");
    let speeds = Speeds {
        translation_m_s: number(
            origin,
            &p("translation_m_s"),
            raw.translation_m_s,
            Some(0.1),
            pos,
            "> 0",
        )?,
        rotation_rad_s: number(
            origin,
            &p("rotation_rad_s"),
            raw.rotation_rad_s,
            Some(0.5),
            pos,
            "> 0",
        )?,
        joint_speed: number(
            origin,
            &p("joint_speed"),
            raw.joint_speed,
            Some(0.5),
            pos,
            "> 0",
        )?,
        joint_max_lead: number(
            origin,
            &p("joint_max_lead"),
            raw.joint_max_lead,
            Some(0.3),
            pos,
            "> 0",
        )?,
        effort_fraction: number(
            origin,
            &p("effort_fraction"),
            raw.effort_fraction,
            Some(1.0),
            |v| v > 0.0 && v <= 1.0,
            "in (0, 1]",
        )?,
    };
    let feel = Feel {
        smoothing_s: number(
            origin,
            &p("smoothing_s"),
            raw.smoothing_s,
            Some(feel.smoothing_s),
            |v| v >= 0.0,
            "≥ 0",
        )?,
        ramp_s: number(
            origin,
            &p("ramp_s"),
            raw.ramp_s,
            Some(feel.ramp_s),
            pos,
            "> 0",
        )?,
        deadzone: number(
            origin,
            &p("deadzone"),
            raw.deadzone,
            Some(feel.deadzone),
            |v| (0.0..1.0).contains(&v),
            "in [0, 1)",
        )?,
        ..*feel
    };
    let check_target = |at: &str, target: &str| -> Result<Option<Target>, TeleopError> {
        let t = Target::parse(target).map_err(|r| err(origin, at, r))?;
        match t {
            Some(Target::Motion { axis, .. }) if !axis.fits(kind) => Err(err(
                origin,
                at,
                format!(
                    "axis `{}` does not belong to a {} space",
                    axis.token(),
                    kind.name()
                ),
            )),
            Some(Target::Select(_) | Target::SelectStep(_))
                if !matches!(kind, Kind::JointPositions | Kind::JointEfforts) =>
            {
                Err(err(
                    origin,
                    at,
                    format!("a {} space has no joints to select", kind.name()),
                ))
            }
            t => Ok(t),
        }
    };
    let mut keys = episode_keys.clone();
    for (key, target) in &raw.keys {
        let at = format!("{path}.keys.{key:?}");
        check_key_name(origin, &at, key)?;
        match check_target(&at, target)? {
            Some(t) => keys.insert(key.clone(), t),
            None => keys.remove(key),
        };
    }
    let mut pad = episode_pad.clone();
    for (input, target) in &raw.pad {
        let at = format!("{path}.pad.{input}");
        let pin = parse_pad_input(origin, &at, input)?;
        let t = check_target(&at, target)?;
        if matches!(pin, PadInput::Axis(_)) && !matches!(t, Some(Target::Motion { .. }) | None) {
            return Err(err(
                origin,
                &at,
                "a stick or trigger can only drive an axis",
            ));
        }
        match t {
            Some(t) => pad.insert(pin, t),
            None => pad.remove(&pin),
        };
    }
    for label in raw.labels.keys() {
        let at = format!("{path}.labels.{label:?}");
        match check_target(&at, label)? {
            Some(Target::Motion { .. }) => {}
            _ => return Err(err(origin, &at, "labels name motions (+AXIS / -AXIS)")),
        }
    }
    Ok(Section {
        speeds,
        feel,
        keys,
        pad,
        labels: raw.labels.clone(),
    })
}

// ---------------------------------------------------------------------------------------------
// The mapper.

/// The shape of the action space, as the mapper drives it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    /// Six axes (`active`: not bounded to 0) and maybe a gripper value.
    Ee { active: [bool; 6], gripper: bool },
    /// `n` joints and maybe a trailing gripper value.
    Joints { n: usize, gripper: bool },
    /// `n` efforts.
    Efforts { n: usize },
    /// Gripper alone.
    Gripper,
    /// `n` choices.
    Discrete { n: u32 },
}

impl Layout {
    fn channels(self) -> usize {
        match self {
            Layout::Ee { .. } => 6,
            Layout::Joints { n, .. } | Layout::Efforts { n } => n,
            Layout::Gripper | Layout::Discrete { .. } => 0,
        }
    }

    fn has_gripper(self) -> bool {
        matches!(
            self,
            Layout::Ee { gripper: true, .. }
                | Layout::Joints { gripper: true, .. }
                | Layout::Gripper
        )
    }
}

/// One key's hold state.
#[derive(Debug, Clone, Copy)]
struct KeyHold {
    /// Down (until a release, or the hold window passes without release events).
    down: bool,
    /// Last press or repeat.
    last: Instant,
    /// Presses since the key went down (1 = first press).
    presses: u32,
}

/// Maps one session's keyboard and gamepad input to actions of its action space (see the
/// module docs for the behaviour).
#[derive(Debug, Clone)]
pub struct Mapper {
    embodiment: String,
    space: ActionSpace,
    layout: Layout,
    /// Control tick, seconds.
    dt: f64,
    section: Section,
    release_events: bool,
    keys: HashMap<String, KeyHold>,
    /// Latest auto-repeat interval seen (between the 2nd and later presses of a held key).
    repeat_interval: Option<Duration>,
    pad: PadState,
    /// Per channel: the command, fraction of full speed (-1..1).
    command: Vec<f64>,
    /// Joint-position targets (joints only, no gripper), empty until reset/observe.
    joint_target: Vec<f64>,
    measured: Vec<f64>,
    gripper_closed: bool,
    selected: usize,
    dither: bool,
    clipped: bool,
}

impl Mapper {
    /// A mapper for `embodiment` driving `space` at `control_rate_hz` with `mapping`'s section
    /// for them (the kind's defaults for an embodiment without one). Errors: a malformed space,
    /// a non-positive rate.
    pub fn new(
        mapping: &Mapping,
        embodiment: &str,
        space: &ActionSpace,
        control_rate_hz: f64,
    ) -> Result<Mapper, TeleopError> {
        let bad = |reason: String| {
            TeleopError::Protocol(format!("cannot map input for {embodiment}: {reason}"))
        };
        if !(control_rate_hz.is_finite() && control_rate_hz > 0.0) {
            return Err(bad(format!("control rate {control_rate_hz} Hz")));
        }
        if space.low.len() != space.high.len() {
            return Err(bad(format!(
                "{} lower bounds but {} upper bounds",
                space.low.len(),
                space.high.len()
            )));
        }
        if let Some(i) = (0..space.low.len()).find(|&i| {
            !(space.low[i].is_finite()
                && space.high[i].is_finite()
                && space.low[i] <= space.high[i])
        }) {
            return Err(bad(format!(
                "dimension {i}: bounds [{}, {}]",
                space.low[i], space.high[i]
            )));
        }
        let dims = space.low.len();
        let gripper_last = space.names.last().is_some_and(|n| n == "gripper");
        let layout = match space.kind {
            ActionKind::EndEffectorDelta => {
                if dims != 6 && dims != 7 {
                    return Err(bad(format!(
                        "an end-effector space has 6 or 7 dimensions, not {dims}"
                    )));
                }
                let mut active = [false; 6];
                for (i, a) in active.iter_mut().enumerate() {
                    *a = space.high[i] > space.low[i];
                }
                Layout::Ee {
                    active,
                    gripper: dims == 7,
                }
            }
            ActionKind::JointPositions => {
                if dims == 0 {
                    return Err(bad("a joint-position space without dimensions".to_owned()));
                }
                let gripper = gripper_last && dims > 1;
                Layout::Joints {
                    n: dims - usize::from(gripper),
                    gripper,
                }
            }
            ActionKind::JointEfforts => Layout::Efforts { n: dims },
            ActionKind::Gripper => Layout::Gripper,
            ActionKind::Discrete { n } => {
                if n == 0 {
                    return Err(bad("a discrete space with no choices".to_owned()));
                }
                Layout::Discrete { n }
            }
        };
        let section = mapping
            .section(embodiment, space.kind)
            .cloned()
            .ok_or_else(|| bad("the mapping has no section for this kind".to_owned()))?;
        Ok(Mapper {
            embodiment: embodiment.to_owned(),
            space: space.clone(),
            layout,
            dt: 1.0 / control_rate_hz,
            section,
            release_events: true,
            keys: HashMap::new(),
            repeat_interval: None,
            pad: PadState::default(),
            command: vec![0.0; layout.channels()],
            joint_target: Vec::new(),
            measured: Vec::new(),
            gripper_closed: false,
            selected: 0,
            dither: false,
            clipped: false,
        })
    }

    /// The embodiment this mapper drives.
    pub fn embodiment(&self) -> &str {
        &self.embodiment
    }

    /// The speeds in force.
    pub fn speeds(&self) -> Speeds {
        self.section.speeds
    }

    /// The feel in force.
    pub fn feel(&self) -> Feel {
        self.section.feel
    }

    /// The control tick, seconds.
    pub fn tick_s(&self) -> f64 {
        self.dt
    }

    /// A key went down (or auto-repeated: `down` again) or up. Returns the command bound to
    /// it, edge-triggered: only when the key was not already held (repeats give nothing).
    /// Motion keys and joint selection return `None`. A gripper toggle is applied here and
    /// returned as [`UiCommand::ToggleGripper`].
    pub fn key(&mut self, key: &str, down: bool, now: Instant) -> Option<UiCommand> {
        let held = self.key_held(key, now);
        if !down {
            if let Some(h) = self.keys.get_mut(key) {
                h.down = false;
            }
            return None;
        }
        match self.keys.get_mut(key) {
            Some(h) if held => {
                if h.presses >= 2 {
                    // The first gap is the keyboard's repeat delay; later gaps are its rate.
                    self.repeat_interval = Some(now.saturating_duration_since(h.last));
                }
                h.presses = h.presses.saturating_add(1);
                h.last = now;
                None
            }
            _ => {
                self.keys.insert(
                    key.to_owned(),
                    KeyHold {
                        down: true,
                        last: now,
                        presses: 1,
                    },
                );
                let target = self.section.keys.get(key).copied();
                target.and_then(|t| self.trigger(t))
            }
        }
    }

    /// Every key released (a UI lost focus).
    pub fn release_all(&mut self) {
        for h in self.keys.values_mut() {
            h.down = false;
        }
    }

    /// Whether the input source reports key releases (browsers, kitty-protocol terminals: the
    /// default) or only presses and auto-repeats, in which case a key is released by its hold
    /// window (see the module docs).
    pub fn set_release_events(&mut self, available: bool) {
        self.release_events = available;
    }

    /// The gamepad's new state; button presses bound to commands give them (edge-triggered),
    /// gripper toggles and joint selection are applied here.
    pub fn pad(&mut self, pad: &PadState, _now: Instant) -> Vec<UiCommand> {
        let pressed = pad.buttons & !self.pad.buttons;
        self.pad = *pad;
        let mut out = Vec::new();
        let targets: Vec<Target> = self
            .section
            .pad
            .iter()
            .filter_map(|(input, t)| match input {
                PadInput::Button(b) if pressed & (1 << b) != 0 => Some(*t),
                _ => None,
            })
            .collect();
        for t in targets {
            if let Some(c) = self.trigger(t) {
                out.push(c);
            }
        }
        out
    }

    /// Start of an episode: joint targets from the measured joints, motion at rest, gripper
    /// open.
    pub fn reset(&mut self, state: &RobotState) {
        self.command.iter_mut().for_each(|c| *c = 0.0);
        self.gripper_closed = false;
        self.dither = false;
        self.measured = state.joint_positions.clone();
        self.joint_target = self.seed_targets();
    }

    /// A new observation: the measured joints the jog leads from (targets are seeded from them
    /// if no reset came first).
    pub fn observe(&mut self, state: &RobotState) {
        self.measured = state.joint_positions.clone();
        if self.joint_target.is_empty() {
            self.joint_target = self.seed_targets();
        }
    }

    fn seed_targets(&self) -> Vec<f64> {
        let Layout::Joints { n, .. } = self.layout else {
            return Vec::new();
        };
        if self.measured.len() < n {
            return Vec::new();
        }
        (0..n)
            .map(|j| self.measured[j].clamp(self.space.low[j], self.space.high[j]))
            .collect()
    }

    /// Toggles the gripper (for a UI button; keys and pad buttons bound to `gripper` do it
    /// themselves).
    pub fn toggle_gripper(&mut self) {
        if self.layout.has_gripper() {
            self.gripper_closed = !self.gripper_closed;
        }
    }

    /// Whether the gripper is commanded closed; `None` without a gripper.
    pub fn gripper_closed(&self) -> Option<bool> {
        self.layout.has_gripper().then_some(self.gripper_closed)
    }

    /// The joint `j` keys move (0-based) and its name; `None` for spaces without joints.
    pub fn selected_joint(&self) -> Option<(usize, &str)> {
        match self.layout {
            Layout::Joints { .. } | Layout::Efforts { .. } => Some((
                self.selected,
                self.space
                    .names
                    .get(self.selected)
                    .map_or("", String::as_str),
            )),
            _ => None,
        }
    }

    /// Whether the last [`Mapper::action`] had to be clipped (or pushed a joint against its
    /// limit).
    pub fn clipped(&self) -> bool {
        self.clipped
    }

    fn trigger(&mut self, target: Target) -> Option<UiCommand> {
        let joints = self.layout.channels();
        match target {
            Target::Ui(UiCommand::ToggleGripper) => {
                self.toggle_gripper();
                Some(UiCommand::ToggleGripper)
            }
            Target::Ui(c) => Some(c),
            Target::SelectStep(step) if joints > 0 => {
                self.selected =
                    (self.selected as i64 + i64::from(step)).rem_euclid(joints as i64) as usize;
                None
            }
            Target::Select(j) if j < joints => {
                self.selected = j;
                None
            }
            _ => None,
        }
    }

    /// Whether `key` counts as held at `now`.
    fn key_held(&self, key: &str, now: Instant) -> bool {
        let Some(h) = self.keys.get(key) else {
            return false;
        };
        if !h.down {
            return false;
        }
        if self.release_events {
            return true;
        }
        let f = &self.section.feel;
        let window = match (h.presses, self.repeat_interval) {
            (1, _) | (_, None) => f.hold_first_s,
            (_, Some(interval)) => {
                (f.hold_repeat_factor * interval.as_secs_f64()).clamp(f.hold_min_s, f.hold_max_s)
            }
        };
        now.saturating_duration_since(h.last).as_secs_f64() < window
    }

    /// Channel index of a motion axis, if it exists in this space.
    fn channel(&self, axis: Axis) -> Option<usize> {
        match (axis, self.layout) {
            (Axis::Ee(i), Layout::Ee { active, .. }) => active[i].then_some(i),
            (Axis::Joint(j), Layout::Joints { n, .. } | Layout::Efforts { n }) => {
                (j < n).then_some(j)
            }
            (Axis::Selected, Layout::Joints { n, .. } | Layout::Efforts { n }) => {
                (self.selected < n).then_some(self.selected)
            }
            _ => None,
        }
    }

    /// Deadzoned gamepad values per analog input.
    fn pad_values(&self) -> [f64; 6] {
        let dz = self.section.feel.deadzone;
        let a = self.pad.axes.map(|v| if v.is_finite() { v } else { 0.0 });
        let stick = |x: f64, y: f64| -> (f64, f64) {
            let r = x.hypot(y);
            if r <= dz || r == 0.0 {
                return (0.0, 0.0);
            }
            let scaled = ((r - dz) / (1.0 - dz)).min(1.0);
            (x / r * scaled, y / r * scaled)
        };
        let trigger = |t: f64| {
            let t = t.clamp(0.0, 1.0);
            if t <= dz {
                0.0
            } else {
                ((t - dz) / (1.0 - dz)).min(1.0)
            }
        };
        let (lx, ly) = stick(a[0], a[1]);
        let (rx, ry) = stick(a[2], a[3]);
        [lx, ly, rx, ry, trigger(a[4]), trigger(a[5])]
    }

    /// Per channel the target (fraction of full speed, -1..1), the discrete push, and whether
    /// any motion input is active.
    fn targets(&self, now: Instant) -> (Vec<f64>, f64, bool) {
        let mut target = vec![0.0; self.layout.channels()];
        let mut push = 0.0;
        let mut active = false;
        let mut add = |this: &Mapper, axis: Axis, v: f64| {
            if v == 0.0 {
                return;
            }
            if axis == Axis::Push {
                if matches!(this.layout, Layout::Discrete { .. }) {
                    push += v;
                    active = true;
                }
            } else if let Some(c) = this.channel(axis) {
                target[c] += v;
                active = true;
            }
        };
        for key in self.keys.keys() {
            if let Some(Target::Motion { axis, sign }) = self.section.keys.get(key)
                && self.key_held(key, now)
            {
                add(self, *axis, *sign);
            }
        }
        let values = self.pad_values();
        for (input, t) in &self.section.pad {
            if let Target::Motion { axis, sign } = t {
                let v = match input {
                    PadInput::Axis(i) => values[*i],
                    PadInput::Button(b) => f64::from(u8::from(self.pad.buttons & (1 << b) != 0)),
                };
                add(self, *axis, sign * v);
            }
        }
        target.iter_mut().for_each(|t| *t = t.clamp(-1.0, 1.0));
        (target, push, active)
    }

    /// Whether any motion input (a motion key, a stick or trigger out of its deadzone, a
    /// motion button) is held at `now`: the dead-man.
    pub fn any_motion_held(&self, now: Instant) -> bool {
        self.targets(now).2
    }

    /// The action to send now (one control tick): smoothed, rate-limited and clipped; see the
    /// module docs for what happens with nothing held.
    pub fn action(&mut self, now: Instant) -> ActionPayload {
        let (target, push, _) = self.targets(now);
        let f = self.section.feel;
        let alpha = if f.smoothing_s > 0.0 {
            1.0 - (-self.dt / f.smoothing_s).exp()
        } else {
            1.0
        };
        let max_step = self.dt / f.ramp_s;
        for (c, t) in self.command.iter_mut().zip(&target) {
            if *t == 0.0 {
                // Dead-man: an axis nothing drives stops at once.
                *c = 0.0;
                continue;
            }
            let filtered = *c + alpha * (t - *c);
            *c += (filtered - *c).clamp(-max_step, max_step);
        }
        let s = self.section.speeds;
        let gripper = f64::from(u8::from(self.gripper_closed));
        let mut pushed_at_limit = false;
        let mut payload = match self.layout {
            Layout::Ee { gripper: has, .. } => {
                let c = &self.command;
                let tr = s.translation_m_s * self.dt;
                let rot = s.rotation_rad_s * self.dt;
                ActionPayload::EndEffectorDelta {
                    translation: [c[0] * tr, c[1] * tr, c[2] * tr],
                    rotation: [c[3] * rot, c[4] * rot, c[5] * rot],
                    gripper: has.then_some(gripper),
                }
            }
            Layout::Joints { n, gripper: has } => {
                if self.joint_target.len() != n {
                    self.joint_target = self.seed_targets();
                }
                if self.joint_target.len() == n {
                    for (j, &c) in self.command.iter().enumerate().take(n) {
                        if c == 0.0 {
                            continue;
                        }
                        let (lo, hi) = (self.space.low[j], self.space.high[j]);
                        let mut t = self.joint_target[j] + c * s.joint_speed * self.dt;
                        if let Some(m) = self.measured.get(j) {
                            t = t.clamp(m - s.joint_max_lead, m + s.joint_max_lead);
                        }
                        if (t >= hi && c > 0.0) || (t <= lo && c < 0.0) {
                            pushed_at_limit = true;
                        }
                        self.joint_target[j] = t.clamp(lo, hi);
                    }
                }
                let mut v = if self.joint_target.len() == n {
                    self.joint_target.clone()
                } else {
                    // No measured joints yet (no reset or observation): the bounds' nearest
                    // point to zero, a documented placeholder the driver never sends in
                    // practice (it resets at every episode start).
                    (0..n)
                        .map(|j| 0.0_f64.clamp(self.space.low[j], self.space.high[j]))
                        .collect()
                };
                if has {
                    v.push(gripper);
                }
                ActionPayload::JointPositions(v)
            }
            Layout::Efforts { n } => ActionPayload::JointEfforts(
                (0..n)
                    .map(|j| {
                        let c = self.command[j];
                        let limit = if c >= 0.0 {
                            self.space.high[j]
                        } else {
                            -self.space.low[j]
                        };
                        c * s.effort_fraction * limit
                    })
                    .collect(),
            ),
            Layout::Gripper => ActionPayload::Gripper(gripper),
            Layout::Discrete { n } => {
                let choice = if push > 0.0 {
                    n - 1
                } else if push < 0.0 {
                    0
                } else if n % 2 == 1 {
                    n / 2
                } else {
                    self.dither = !self.dither;
                    n / 2 - u32::from(self.dither)
                };
                ActionPayload::Discrete(choice)
            }
        };
        self.clipped = clip(&self.space, &mut payload) || pushed_at_limit;
        payload
    }

    /// Key legend for a HUD: `("w/s", "away/toward")` lines for the motions of this space
    /// (axes the space bounds to 0 and joints it does not have are left out), then the gripper,
    /// joint selection and episode commands.
    pub fn legend(&self) -> Vec<(String, String)> {
        let mut by_target: Vec<(Target, Vec<String>)> = Vec::new();
        let mut keys: Vec<&String> = self.section.keys.keys().collect();
        keys.sort_by_key(|k| (k.len() > 1, k.as_str()));
        for key in keys {
            let t = self.section.keys[key];
            match by_target.iter_mut().find(|(x, _)| *x == t) {
                Some((_, ks)) => ks.push(key.clone()),
                None => by_target.push((t, vec![key.clone()])),
            }
        }
        let keys_of = |t: Target| -> Option<String> {
            by_target
                .iter()
                .find(|(x, _)| *x == t)
                .map(|(_, ks)| ks.join(","))
        };
        let label = |axis: Axis, sign: f64| -> String {
            let token = format!("{}{}", if sign > 0.0 { "+" } else { "-" }, axis.token());
            if let Some(l) = self.section.labels.get(&token) {
                return l.clone();
            }
            match axis {
                Axis::Joint(j) => format!(
                    "{}{}",
                    if sign > 0.0 { "+" } else { "-" },
                    self.space
                        .names
                        .get(j)
                        .map_or(token.as_str(), String::as_str)
                ),
                Axis::Selected => format!("{} selected joint", if sign > 0.0 { "+" } else { "-" }),
                _ => token,
            }
        };
        let mut axes: Vec<Axis> = Vec::new();
        match self.layout {
            Layout::Ee { active, .. } => {
                axes.extend((0..6).filter(|&i| active[i]).map(Axis::Ee));
            }
            Layout::Joints { n, .. } | Layout::Efforts { n } => {
                axes.push(Axis::Selected);
                axes.extend((0..n).map(Axis::Joint));
            }
            Layout::Discrete { .. } => axes.push(Axis::Push),
            Layout::Gripper => {}
        }
        let mut out = Vec::new();
        for axis in axes {
            let plus = keys_of(Target::Motion { axis, sign: 1.0 });
            let minus = keys_of(Target::Motion { axis, sign: -1.0 });
            match (plus, minus) {
                (Some(p), Some(m)) => out.push((
                    format!("{p}/{m}"),
                    format!("{}/{}", label(axis, 1.0), label(axis, -1.0)),
                )),
                (Some(p), None) => out.push((p, label(axis, 1.0))),
                (None, Some(m)) => out.push((m, label(axis, -1.0))),
                (None, None) => {}
            }
        }
        if let Some((j, name)) = self.selected_joint()
            && let Layout::Joints { n, .. } | Layout::Efforts { n } = self.layout
        {
            let direct: Vec<String> = (0..n.min(MAX_JOINTS))
                .filter_map(|j| keys_of(Target::Select(j)))
                .collect();
            let step = [
                keys_of(Target::SelectStep(-1)),
                keys_of(Target::SelectStep(1)),
            ]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>();
            let mut ks = Vec::new();
            if !direct.is_empty() {
                ks.push(direct.join(","));
            }
            if !step.is_empty() {
                ks.push(step.join("/"));
            }
            if !ks.is_empty() {
                out.push((ks.join(" "), format!("select joint (now {} {name})", j + 1)));
            }
        }
        if self.layout.has_gripper()
            && let Some(k) = keys_of(Target::Ui(UiCommand::ToggleGripper))
        {
            out.push((k, "gripper open/close".to_owned()));
        }
        for (c, what) in [
            (UiCommand::Start, "start episode"),
            (UiCommand::Discard, "discard take, record again"),
            (UiCommand::Next, "end take, next"),
            (UiCommand::Pause, "pause"),
            (UiCommand::Quit, "quit"),
        ] {
            if let Some(k) = keys_of(Target::Ui(c)) {
                out.push((k, what.to_owned()));
            }
        }
        out
    }

    /// Gamepad legend, like [`Mapper::legend`]: `("left_x", "+y/-y")` lines.
    pub fn pad_legend(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (input, t) in &self.section.pad {
            let what = match *t {
                Target::Motion { axis, sign } => {
                    if axis != Axis::Push && axis != Axis::Selected && self.channel(axis).is_none()
                    {
                        continue;
                    }
                    if axis == Axis::Push && !matches!(self.layout, Layout::Discrete { .. }) {
                        continue;
                    }
                    let token =
                        |s: f64| format!("{}{}", if s > 0.0 { "+" } else { "-" }, axis.token());
                    let name = |s: f64| {
                        self.section
                            .labels
                            .get(&token(s))
                            .cloned()
                            .unwrap_or_else(|| token(s))
                    };
                    match input {
                        PadInput::Axis(i) if *i < 4 => format!("{}/{}", name(sign), name(-sign)),
                        _ => name(sign),
                    }
                }
                Target::Ui(UiCommand::ToggleGripper) if !self.layout.has_gripper() => continue,
                Target::Ui(c) => c.name().to_owned(),
                Target::SelectStep(s) => {
                    format!("select {}", if s > 0 { "next" } else { "previous" })
                }
                Target::Select(j) => format!("select joint {}", j + 1),
            };
            out.push((input.name().to_owned(), what));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_sim::embodiment::{ActionSpaceDecl, builtin, builtin_names};
    use corral_sim::{EnvConfig, build_env, embodiments_for, tasks};

    /// One robot and action space as the simulator declares them.
    struct Robot {
        name: String,
        space: ActionSpace,
        rate: f64,
        state: RobotState,
    }

    /// Every built-in robot (config/robots) × every action space it declares, with the space,
    /// rate and initial state of a real environment (built once per test binary).
    fn robots() -> &'static [Robot] {
        static ROBOTS: std::sync::OnceLock<Vec<Robot>> = std::sync::OnceLock::new();
        ROBOTS.get_or_init(build_robots)
    }

    fn build_robots() -> Vec<Robot> {
        let mut out = Vec::new();
        for name in builtin_names() {
            let e = builtin(&name).unwrap();
            for decl in &e.declaration.action_spaces {
                let task = if e.is_arm() {
                    match decl {
                        ActionSpaceDecl::JointPositions => "reach-joints".to_owned(),
                        _ => "reach".to_owned(),
                    }
                } else {
                    tasks()
                        .iter()
                        .find(|t| embodiments_for(t).unwrap_or_default().contains(&name))
                        .unwrap()
                        .to_string()
                };
                let mut env = build_env(&EnvConfig::on(&task, &name)).unwrap();
                let observed = env.reset(0);
                out.push(Robot {
                    name: name.clone(),
                    space: env.spec().action_space.clone(),
                    rate: env.spec().control_rate_hz,
                    state: observed.state,
                });
            }
        }
        out
    }

    fn robot(name: &str, kind: ActionKind) -> &'static Robot {
        robots()
            .iter()
            .find(|r| r.name == name && r.space.kind == kind)
            .unwrap()
    }

    fn mapper(r: &Robot) -> Mapper {
        let mut m = Mapper::new(&Mapping::builtin(), &r.name, &r.space, r.rate).unwrap();
        m.reset(&r.state);
        m
    }

    fn at(t0: Instant, tick: u32, rate: f64) -> Instant {
        t0 + Duration::from_secs_f64(f64::from(tick) / rate)
    }

    /// Holds `key` for `ticks` control ticks and returns the last action.
    fn hold(m: &mut Mapper, key: &str, ticks: u32, rate: f64, t0: Instant) -> ActionPayload {
        m.key(key, true, t0);
        let mut last = None;
        for k in 0..ticks {
            last = Some(m.action(at(t0, k, rate)));
        }
        m.key(key, false, at(t0, ticks, rate));
        last.unwrap()
    }

    fn ee(p: &ActionPayload) -> ([f64; 3], [f64; 3], Option<f64>) {
        match p {
            ActionPayload::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            } => (*translation, *rotation, *gripper),
            other => panic!("expected an end-effector delta, got {other:?}"),
        }
    }

    #[test]
    fn the_builtin_file_maps_every_robot_and_space_in_config_robots() {
        let mapping = Mapping::builtin();
        let all = robots();
        assert!(
            all.len() >= 8,
            "expected every robot's spaces, got {}",
            all.len()
        );
        for r in all {
            assert!(
                mapping.covers(&r.name, r.space.kind),
                "config/teleop.toml has no [embodiments.{}.{}] section",
                r.name,
                Kind::of(r.space.kind).name()
            );
            let m = mapper(r);
            let legend = m.legend();
            // Every dimension the space lets move has a key each way.
            let moving = match m.layout {
                Layout::Ee { active, .. } => active.iter().filter(|a| **a).count(),
                Layout::Joints { .. } | Layout::Efforts { .. } | Layout::Discrete { .. } => 1,
                Layout::Gripper => 0,
            };
            let motion_lines = legend.iter().filter(|(k, _)| k.contains('/')).count();
            assert!(
                motion_lines >= moving,
                "{} {:?}: {motion_lines} motion lines for {moving} axes: {legend:?}",
                r.name,
                r.space.kind
            );
            for cmd in [
                "start episode",
                "discard take, record again",
                "end take, next",
                "pause",
                "quit",
            ] {
                assert!(
                    legend.iter().any(|(_, w)| w == cmd),
                    "{}: no key for {cmd}",
                    r.name
                );
            }
            if m.layout.has_gripper() {
                assert!(
                    legend.iter().any(|(_, w)| w.starts_with("gripper")),
                    "{}",
                    r.name
                );
            }
        }
    }

    #[test]
    fn end_effector_keys_move_one_axis_each_with_the_right_sign() {
        // (key, dimension in [dx dy dz rx ry rz], sign)
        let table = [
            ("w", 0, -1.0),
            ("s", 0, 1.0),
            ("a", 1, -1.0),
            ("d", 1, 1.0),
            ("r", 2, 1.0),
            ("f", 2, -1.0),
            ("u", 3, 1.0),
            ("o", 3, -1.0),
            ("i", 4, 1.0),
            ("k", 4, -1.0),
            ("j", 5, 1.0),
            ("l", 5, -1.0),
        ];
        for name in ["franka", "ur5", "planar2"] {
            let r = robot(name, ActionKind::EndEffectorDelta);
            for (key, dim, sign) in table {
                let mut m = mapper(r);
                let (t, rot, g) = ee(&hold(&mut m, key, 60, r.rate, Instant::now()));
                let v = [t[0], t[1], t[2], rot[0], rot[1], rot[2]];
                let moves = r.space.high[dim] > 0.0;
                for (i, x) in v.iter().enumerate() {
                    if i == dim && moves {
                        assert!(
                            x * sign > 0.0,
                            "{name} {key}: dim {i} = {x}, want sign {sign}"
                        );
                        let full = if i < 3 {
                            m.speeds().translation_m_s
                        } else {
                            m.speeds().rotation_rad_s
                        } / r.rate;
                        assert!(
                            (x.abs() - full).abs() < 1e-3 * full,
                            "{name} {key}: {x} vs {full}"
                        );
                    } else {
                        assert_eq!(*x, 0.0, "{name} {key}: dim {i} moved");
                    }
                }
                assert_eq!(
                    g.is_some(),
                    r.space.low.len() == 7,
                    "{name}: gripper presence"
                );
            }
        }
        // planar2 moves only in the plane: z and rotations are bounded to 0.
        let r = robot("planar2", ActionKind::EndEffectorDelta);
        assert_eq!(r.space.low.len(), 6);
    }

    #[test]
    fn gripper_is_a_toggle_kept_across_motion_and_opened_by_reset() {
        for kind in [ActionKind::EndEffectorDelta, ActionKind::JointPositions] {
            let r = robot("franka", kind);
            let mut m = mapper(r);
            let t0 = Instant::now();
            let gripper = |p: &ActionPayload| *p.values().last().unwrap();
            assert_eq!(gripper(&m.action(t0)), 0.0);
            assert_eq!(m.key("space", true, t0), Some(UiCommand::ToggleGripper));
            m.key("space", false, t0);
            let moved = hold(&mut m, "w", 10, r.rate, t0);
            assert_eq!(gripper(&moved), 1.0, "{kind:?}: closed while moving");
            assert_eq!(
                gripper(&m.action(t0)),
                1.0,
                "{kind:?}: still closed at rest"
            );
            assert_eq!(m.key("space", true, t0), Some(UiCommand::ToggleGripper));
            assert_eq!(gripper(&m.action(t0)), 0.0);
            m.key("space", false, t0);
            m.toggle_gripper();
            assert_eq!(m.gripper_closed(), Some(true));
            m.reset(&r.state);
            assert_eq!(m.gripper_closed(), Some(false));
        }
        let r = robot("planar2", ActionKind::EndEffectorDelta);
        let mut m = mapper(r);
        m.toggle_gripper();
        assert_eq!(m.gripper_closed(), None);
        assert_eq!(ee(&m.action(Instant::now())).2, None);
    }

    #[test]
    fn efforts_and_discrete_keys_per_robot() {
        let r = robot("pendulum", ActionKind::JointEfforts);
        for (key, sign) in [("a", 1.0), ("left", 1.0), ("d", -1.0), ("right", -1.0)] {
            let mut m = mapper(r);
            let ActionPayload::JointEfforts(u) = hold(&mut m, key, 20, r.rate, Instant::now())
            else {
                panic!("pendulum takes efforts");
            };
            assert_eq!(u.len(), 1);
            assert!((u[0] - sign * 2.0).abs() < 1e-9, "{key}: {u:?}");
        }
        let r = robot("cartpole", ActionKind::Discrete { n: 2 });
        for (key, want) in [("a", 0), ("left", 0), ("d", 1), ("right", 1)] {
            let mut m = mapper(r);
            for tick in 0..3 {
                let t0 = Instant::now();
                m.key(key, true, t0);
                assert_eq!(
                    m.action(t0),
                    ActionPayload::Discrete(want),
                    "{key} tick {tick}"
                );
            }
        }
    }

    #[test]
    fn discrete_neutral_is_zero_net_push() {
        let r = robot("cartpole", ActionKind::Discrete { n: 2 });
        let mut m = mapper(r);
        let t0 = Instant::now();
        let idle: Vec<_> = (0..6).map(|_| m.action(t0)).collect();
        let pushes: u32 = idle
            .iter()
            .map(|p| match p {
                ActionPayload::Discrete(v) => *v,
                other => panic!("{other:?}"),
            })
            .sum();
        assert_eq!(pushes, 3, "alternating 0/1: {idle:?}");
        assert_ne!(idle[0], idle[1]);
        // Both directions held cancel out.
        m.key("a", true, t0);
        m.key("d", true, t0);
        assert!(m.any_motion_held(t0));
        let (a, b) = (m.action(t0), m.action(t0));
        assert_ne!(a, b, "both held: neutral alternation");
        // An odd number of choices has a true middle.
        let space = ActionSpace {
            kind: ActionKind::Discrete { n: 3 },
            low: vec![],
            high: vec![],
            names: vec!["push".into()],
        };
        let mut m = Mapper::new(&Mapping::builtin(), "cartpole", &space, 50.0).unwrap();
        assert_eq!(m.action(t0), ActionPayload::Discrete(1));
        assert_eq!(m.action(t0), ActionPayload::Discrete(1));
        m.key("d", true, t0);
        assert_eq!(m.action(t0), ActionPayload::Discrete(2));
    }

    #[test]
    fn releasing_stops_motion_on_the_next_action() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let mut m = mapper(r);
        let t0 = Instant::now();
        m.key("d", true, t0);
        for k in 0..20 {
            m.action(at(t0, k, r.rate));
        }
        assert!(ee(&m.action(at(t0, 20, r.rate))).0[1] > 0.0);
        assert!(m.any_motion_held(at(t0, 20, r.rate)));
        m.key("d", false, at(t0, 21, r.rate));
        assert!(!m.any_motion_held(at(t0, 21, r.rate)));
        let (t, rot, _) = ee(&m.action(at(t0, 21, r.rate)));
        assert_eq!(
            (t, rot),
            ([0.0; 3], [0.0; 3]),
            "no smoothing tail after release"
        );
        // Efforts too.
        let r = robot("pendulum", ActionKind::JointEfforts);
        let mut m = mapper(r);
        hold(&mut m, "a", 10, r.rate, t0);
        assert_eq!(m.action(t0), ActionPayload::JointEfforts(vec![0.0]));
        // Focus lost: everything released.
        m.key("a", true, t0);
        m.release_all();
        assert_eq!(m.action(t0), ActionPayload::JointEfforts(vec![0.0]));
    }

    #[test]
    fn without_release_events_keys_release_after_the_adaptive_hold_window() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let mut m = mapper(r);
        m.set_release_events(false);
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let moving = |m: &mut Mapper, t: Instant| ee(&m.action(t)).0[1] != 0.0;
        // A single tap holds for the first-press window (covering the repeat delay).
        m.key("d", true, t0);
        assert!(moving(&mut m, ms(300)));
        assert!(moving(&mut m, ms(540)));
        assert!(
            !moving(&mut m, ms(560)),
            "released 0.55 s after a lone press"
        );
        // Auto-repeat: delay 500 ms, then every 33 ms.
        let start = 1000;
        m.key("d", true, ms(start));
        let mut last = start + 500;
        m.key("d", true, ms(last));
        for _ in 0..20 {
            last += 33;
            assert_eq!(m.key("d", true, ms(last)), None);
            assert!(moving(&mut m, ms(last + 1)));
        }
        // 2.5 × 33 ms = 82 ms, clamped up to hold_min_s = 100 ms.
        assert!(moving(&mut m, ms(last + 90)));
        assert!(
            !moving(&mut m, ms(last + 101)),
            "released after the repeats stopped"
        );
        assert!(!m.any_motion_held(ms(last + 101)));
        // A keyboard with a slow repeat (100 ms) gets a window of 250 ms. (The repeat rate is
        // the keyboard's, learnt once per client: a new mapper stands for another keyboard.)
        let mut m = mapper(r);
        m.set_release_events(false);
        let base = last + 1000;
        m.key("d", true, ms(base));
        m.key("d", true, ms(base + 500));
        m.key("d", true, ms(base + 600));
        m.key("d", true, ms(base + 700));
        assert!(moving(&mut m, ms(base + 940)));
        assert!(!moving(&mut m, ms(base + 960)));
        // A real release still counts at once.
        m.key("d", true, ms(base + 2000));
        m.key("d", false, ms(base + 2010));
        assert!(!moving(&mut m, ms(base + 2011)));
    }

    #[test]
    fn tapped_effort_keys_release_by_their_hold_window() {
        // The pendulum in a terminal without releases: `a` tapped three times, then `d`.
        let r = robot("pendulum", ActionKind::JointEfforts);
        let mut m = mapper(r);
        m.set_release_events(false);
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let u = |m: &mut Mapper, t: Instant| match m.action(t) {
            ActionPayload::JointEfforts(u) => u[0],
            other => panic!("{other:?}"),
        };
        for t in [110, 264, 418] {
            m.key("a", true, ms(t));
            assert!(u(&mut m, ms(t + 5)) > 0.0, "a at {t} ms");
        }
        assert!(
            u(&mut m, ms(700)) > 0.0,
            "within 2.5 × 154 ms of the last tap"
        );
        assert_eq!(u(&mut m, ms(900)), 0.0, "a released by its hold window");
        m.key("d", true, ms(1376));
        let mut last = 0.0;
        for t in (1380..1500).step_by(50) {
            last = u(&mut m, ms(t));
        }
        assert!(last < -0.5, "d drives clockwise: {last}");
    }

    #[test]
    fn commands_are_edge_triggered() {
        let r = robot("ur5", ActionKind::EndEffectorDelta);
        for release_events in [true, false] {
            let mut m = mapper(r);
            m.set_release_events(release_events);
            let t0 = Instant::now();
            let ms = |n: u64| t0 + Duration::from_millis(n);
            assert_eq!(m.key("enter", true, ms(0)), Some(UiCommand::Start));
            assert_eq!(m.key("enter", true, ms(500)), None, "auto-repeat");
            assert_eq!(m.key("enter", true, ms(530)), None, "auto-repeat");
            m.key("enter", false, ms(540));
            assert_eq!(m.key("enter", true, ms(2000)), Some(UiCommand::Start));
            assert_eq!(m.key("backspace", true, ms(2000)), Some(UiCommand::Discard));
            assert_eq!(m.key("n", true, ms(2000)), Some(UiCommand::Next));
            assert_eq!(m.key("p", true, ms(2000)), Some(UiCommand::Pause));
            assert_eq!(m.key("q", true, ms(2000)), Some(UiCommand::Quit));
            assert_eq!(m.key("esc", true, ms(2000)), Some(UiCommand::Quit));
            assert_eq!(
                m.key("w", true, ms(2000)),
                None,
                "motion keys give no command"
            );
            assert_eq!(m.key("x", true, ms(2000)), None, "unbound");
        }
    }

    #[test]
    fn smoothing_converges_and_the_rate_limit_holds() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let mut m = mapper(r);
        let full = m.speeds().translation_m_s / r.rate;
        let max_step = full * (1.0 / r.rate) / m.feel().ramp_s;
        let t0 = Instant::now();
        m.key("s", true, t0);
        let mut prev = 0.0;
        let mut xs = Vec::new();
        for k in 0..100 {
            let x = ee(&m.action(at(t0, k, r.rate))).0[0];
            assert!(
                x - prev <= max_step + 1e-12,
                "tick {k}: step {} > {max_step}",
                x - prev
            );
            assert!(x >= prev, "monotone toward the target");
            xs.push(x);
            prev = x;
        }
        assert!(xs[0] < full, "the first tick is not a full step: {}", xs[0]);
        assert!(
            (prev - full).abs() < 1e-6 * full,
            "converged: {prev} vs {full}"
        );

        // The filter alone (no rate limit): the first-order step response 1 - (1 - α)^k.
        let fast = Mapping::builtin()
            .overlay("[feel]\nramp_s = 0.000001\n", "test.toml")
            .unwrap();
        let mut m = Mapper::new(&fast, "franka", &r.space, r.rate).unwrap();
        m.key("s", true, t0);
        let alpha = 1.0 - (-(1.0 / r.rate) / m.feel().smoothing_s).exp();
        for k in 1..=10 {
            let x = ee(&m.action(t0)).0[0];
            let want = full * (1.0 - (1.0 - alpha).powi(k));
            assert!((x - want).abs() < 1e-12, "tick {k}: {x} vs {want}");
        }
        // No smoothing, rate limit only: a linear ramp reaching full speed after ramp_s.
        let ramp = Mapping::builtin()
            .overlay("[feel]\nsmoothing_s = 0.0\nramp_s = 0.1\n", "test.toml")
            .unwrap();
        let mut m = Mapper::new(&ramp, "franka", &r.space, r.rate).unwrap();
        m.key("s", true, t0);
        let xs: Vec<f64> = (0..6).map(|_| ee(&m.action(t0)).0[0]).collect();
        for (k, x) in xs.iter().enumerate() {
            let want = (full * 0.2 * (k as f64 + 1.0)).min(full);
            assert!((x - want).abs() < 1e-12, "tick {k}: {x} vs {want}");
        }
    }

    #[test]
    fn clip_clamps_to_the_bounds() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let mut p = ActionPayload::EndEffectorDelta {
            translation: [0.5, -0.5, 0.005],
            rotation: [f64::NAN, 0.0, 1.0],
            gripper: Some(3.0),
        };
        assert!(clip(&r.space, &mut p));
        assert_eq!(
            p,
            ActionPayload::EndEffectorDelta {
                translation: [0.01, -0.01, 0.005],
                rotation: [0.0, 0.0, 0.05],
                gripper: Some(1.0),
            }
        );
        assert!(!clip(&r.space, &mut p), "already inside");
        corral_sim::validate_action(&r.space, &p).unwrap();
        // planar2: z and rotations are bounded to 0; no gripper.
        let r = robot("planar2", ActionKind::EndEffectorDelta);
        let mut p = ActionPayload::EndEffectorDelta {
            translation: [0.001, 0.002, 0.003],
            rotation: [0.1, 0.0, 0.0],
            gripper: Some(1.0),
        };
        assert!(clip(&r.space, &mut p));
        corral_sim::validate_action(&r.space, &p).unwrap();
        assert_eq!(ee(&p), ([0.001, 0.002, 0.0], [0.0; 3], None));
        // Efforts, joints and discrete choices.
        let r = robot("pendulum", ActionKind::JointEfforts);
        let mut p = ActionPayload::JointEfforts(vec![-7.0]);
        assert!(clip(&r.space, &mut p));
        assert_eq!(p, ActionPayload::JointEfforts(vec![-2.0]));
        let r = robot("cartpole", ActionKind::Discrete { n: 2 });
        let mut p = ActionPayload::Discrete(5);
        assert!(clip(&r.space, &mut p));
        assert_eq!(p, ActionPayload::Discrete(1));
        let r = robot("ur5", ActionKind::JointPositions);
        let mut p = ActionPayload::JointPositions(vec![100.0; r.space.low.len()]);
        assert!(clip(&r.space, &mut p));
        assert_eq!(p.values(), r.space.high);
        // Wrong size or kind: left for the worker to reject.
        let mut p = ActionPayload::JointPositions(vec![100.0; 2]);
        assert!(!clip(&r.space, &mut p));
        assert_eq!(p, ActionPayload::JointPositions(vec![100.0; 2]));
    }

    #[test]
    fn too_fast_a_mapping_is_clipped_client_side() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let fast = Mapping::builtin()
            .overlay(
                "[embodiments.franka.end_effector_delta]\ntranslation_m_s = 5.0\n",
                "fast.toml",
            )
            .unwrap();
        let mut m = Mapper::new(&fast, "franka", &r.space, r.rate).unwrap();
        let p = hold(&mut m, "d", 40, r.rate, Instant::now());
        assert!(m.clipped());
        assert_eq!(ee(&p).0, [0.0, 0.01, 0.0]);
        corral_sim::validate_action(&r.space, &p).unwrap();
        assert!(!{
            m.action(Instant::now());
            m.clipped()
        });
    }

    #[test]
    fn joint_jog_starts_from_the_measured_joints_and_holds_when_released() {
        for name in ["franka", "ur5", "planar2"] {
            let r = robot(name, ActionKind::JointPositions);
            let n = r.state.joint_positions.len();
            let mut m = mapper(r);
            let t0 = Instant::now();
            let joints = |p: &ActionPayload| match p {
                ActionPayload::JointPositions(v) => v[..n].to_vec(),
                other => panic!("{other:?}"),
            };
            // At rest: exactly the measured joints.
            let rest = m.action(t0);
            assert_eq!(joints(&rest), r.state.joint_positions, "{name}");
            assert_eq!(rest.values().len(), r.space.low.len());
            // Select the last joint with its digit, jog it up.
            let last = n.min(7);
            m.key(&last.to_string(), true, t0);
            m.key(&last.to_string(), false, t0);
            assert_eq!(m.selected_joint().unwrap().0, last - 1);
            let moved = joints(&hold(&mut m, "w", 10, r.rate, t0));
            for (j, (now, was)) in moved.iter().zip(&r.state.joint_positions).enumerate() {
                if j == last - 1 {
                    assert!(now > was, "{name}: joint {j} did not rise");
                    assert!(now - was < m.speeds().joint_speed * 10.0 / r.rate + 1e-12);
                } else {
                    assert_eq!(now, was, "{name}: joint {j} moved");
                }
            }
            // Released: the target holds, whatever the measurement does.
            let mut drifted = r.state.clone();
            drifted.joint_positions[last - 1] -= 0.01;
            m.observe(&drifted);
            for _ in 0..5 {
                assert_eq!(joints(&m.action(t0)), moved, "{name}: target held");
            }
            // select-/select+ cycle, and jog down moves the first joint.
            m.key("1", true, t0);
            m.key("1", false, t0);
            let down = joints(&hold(&mut m, "s", 5, r.rate, t0));
            assert!(down[0] < moved[0], "{name}: joint 0 went down");
            m.key("a", true, t0);
            assert_eq!(
                m.selected_joint().unwrap().0,
                n - 1,
                "{name}: select- wraps"
            );
            // A new episode starts from the new measurement.
            m.reset(&drifted);
            assert_eq!(joints(&m.action(t0)), drifted.joint_positions);
        }
    }

    #[test]
    fn joint_jog_leads_the_measurement_by_at_most_the_max_lead_and_stops_at_limits() {
        let r = robot("franka", ActionKind::JointPositions);
        let mut m = mapper(r);
        let t0 = Instant::now();
        let lead = m.speeds().joint_max_lead;
        // Measurement stuck (a blocked joint): the target stops at measured + lead.
        let p = hold(&mut m, "w", 200, r.rate, t0);
        let target = p.values()[0];
        assert!(
            (target - (r.state.joint_positions[0] + lead)).abs() < 1e-9,
            "{target}"
        );
        // Measured at the upper limit: the target stays at the limit and reports clipping.
        let mut at_limit = r.state.clone();
        at_limit.joint_positions[0] = r.space.high[0];
        m.reset(&at_limit);
        let p = hold(&mut m, "w", 20, r.rate, t0);
        assert_eq!(p.values()[0], r.space.high[0]);
        assert!(m.clipped());
        corral_sim::validate_action(&r.space, &p).unwrap();
    }

    #[test]
    fn gamepad_sticks_have_a_radial_deadzone_and_map_per_embodiment() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let mut m = mapper(r);
        let t0 = Instant::now();
        let mut pad = PadState::default();
        // Inside the deadzone on each axis and radially: nothing moves.
        pad.axes[pad_axis::LEFT_X] = 0.1;
        pad.axes[pad_axis::LEFT_Y] = 0.1;
        m.pad(&pad, t0);
        assert!(!m.any_motion_held(t0));
        assert_eq!(ee(&m.action(t0)).0, [0.0; 3]);
        // Each axis inside 0.15 but the deflection (0.17) outside: radial, so it moves.
        pad.axes[pad_axis::LEFT_X] = 0.12;
        pad.axes[pad_axis::LEFT_Y] = 0.12;
        m.pad(&pad, t0);
        assert!(m.any_motion_held(t0));
        let (t, _, _) = ee(&m.action(t0));
        assert!(t[1] > 0.0 && t[0] < 0.0, "stick right+up = +y, -x: {t:?}");
        // Full deflection up: full speed away (-x), nothing else.
        pad.axes = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        m.pad(&pad, t0);
        let mut x = 0.0;
        for _ in 0..100 {
            let (t, rot, _) = ee(&m.action(t0));
            assert_eq!((t[1], t[2], rot), (0.0, 0.0, [0.0; 3]));
            x = t[0];
        }
        let full = m.speeds().translation_m_s / r.rate;
        assert!((x + full).abs() < 1e-6 * full, "{x}");
        // Half deflection: rescaled past the deadzone.
        pad.axes = [0.0, 0.5, 0.0, 0.0, 0.0, 0.0];
        m.pad(&pad, t0);
        for _ in 0..100 {
            x = ee(&m.action(t0)).0[0];
        }
        let want = -full * (0.5 - 0.15) / 0.85;
        assert!((x - want).abs() < 1e-6 * full, "{x} vs {want}");
        // Centred: stops at once.
        m.pad(&PadState::default(), t0);
        assert_eq!(ee(&m.action(t0)).0, [0.0; 3]);
        // Buttons: edges give commands; holding gives nothing more.
        let south = PadState {
            buttons: PadButton::South.bit(),
            ..PadState::default()
        };
        assert_eq!(m.pad(&south, t0), vec![UiCommand::ToggleGripper]);
        assert_eq!(m.gripper_closed(), Some(true));
        assert_eq!(m.pad(&south, t0), vec![]);
        let start = PadState {
            buttons: PadButton::South.bit() | PadButton::Start.bit(),
            ..PadState::default()
        };
        assert_eq!(m.pad(&start, t0), vec![UiCommand::Start]);
        assert_eq!(m.gripper_closed(), Some(true));
        // A d-pad button drives a rotation at full speed.
        let dpad = PadState {
            buttons: PadButton::DPadUp.bit(),
            ..PadState::default()
        };
        m.pad(&dpad, t0);
        assert!(ee(&m.action(t0)).1[1] > 0.0, "dpad up = +pitch");
        // Triggers have a deadzone too (joint spaces: right trigger jogs the selected joint).
        let r = robot("ur5", ActionKind::JointPositions);
        let mut m = mapper(r);
        let mut pad = PadState::default();
        pad.axes[pad_axis::RIGHT_TRIGGER] = 0.1;
        m.pad(&pad, t0);
        assert!(!m.any_motion_held(t0));
        pad.axes[pad_axis::RIGHT_TRIGGER] = 1.0;
        m.pad(&pad, t0);
        let p = m.action(t0);
        assert!(p.values()[0] > r.state.joint_positions[0]);
        // The pendulum's own section: stick right = clockwise = negative torque.
        let r = robot("pendulum", ActionKind::JointEfforts);
        let mut m = mapper(r);
        let pad = PadState {
            axes: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            buttons: 0,
        };
        m.pad(&pad, t0);
        let mut u = 0.0;
        for _ in 0..20 {
            u = m.action(t0).values()[0];
        }
        assert!((u + 2.0).abs() < 1e-9, "{u}");
        // Cart-pole: stick left pushes left.
        let r = robot("cartpole", ActionKind::Discrete { n: 2 });
        let mut m = mapper(r);
        let pad = PadState {
            axes: [-0.9, 0.0, 0.0, 0.0, 0.0, 0.0],
            buttons: 0,
        };
        m.pad(&pad, t0);
        assert_eq!(m.action(t0), ActionPayload::Discrete(0));
        assert_eq!(m.action(t0), ActionPayload::Discrete(0));
    }

    #[test]
    fn toml_errors_name_the_origin_and_the_key() {
        let cases = [
            (
                "[kinds.discrete]\nkeys = { x = \"+q\" }\n",
                "kinds.discrete.keys.\"x\"",
            ),
            (
                "[kinds.discrete]\nkeys = { ctrl = \"+push\" }\n",
                "unknown key name \"ctrl\"",
            ),
            (
                "[kinds.discrete]\nkeys = { x = \"+x\" }\n",
                "kinds.discrete.keys.\"x\": axis `x` does not belong",
            ),
            ("[feel]\nsmothing_s = 0.1\n", "smothing_s"),
            (
                "[feel]\ndeadzone = 1.5\n",
                "feel.deadzone: 1.5 is not in [0, 1)",
            ),
            ("[feel]\nhold_min_s = 2.0\n", "feel.hold_min_s"),
            (
                "[embodiments.franka.joint_positions]\njoint_speed = -1\n",
                "embodiments.franka.joint_positions.joint_speed",
            ),
            (
                "[embodiments.franka.wheels]\n",
                "embodiments.franka.wheels: unknown action space kind",
            ),
            (
                "[kinds.joint_positions]\npad = { left_x = \"gripper\" }\n",
                "kinds.joint_positions.pad.left_x",
            ),
            (
                "[kinds.joint_positions]\npad = { paddle = \"+j\" }\n",
                "kinds.joint_positions.pad.paddle: unknown gamepad input",
            ),
            (
                "[episode]\nkeys = { z = \"+x\" }\n",
                "episode.keys.\"z\": only commands",
            ),
            (
                "[kinds.joint_positions]\nkeys = { z = \"+j99\" }\n",
                "kinds.joint_positions.keys.\"z\"",
            ),
            (
                "[kinds.discrete]\nkeys = { z = \"select3\" }\n",
                "has no joints to select",
            ),
            (
                "[kinds.discrete]\nlabels = { \"start\" = \"go\" }\n",
                "kinds.discrete.labels",
            ),
        ];
        for (text, want) in cases {
            let e = Mapping::builtin()
                .overlay(text, "mine.toml")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("mine.toml: "), "{e}");
            assert!(e.contains(want), "{text:?}: {e:?} lacks {want:?}");
        }
        // A complete file needs [feel].
        let e = Mapping::from_toml("", "empty.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty.toml: feel.smoothing_s: missing"), "{e}");
        let e = Mapping::from_toml("feel = 3", "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("bad.toml: "), "{e}");
    }

    #[test]
    fn overlay_replaces_entries_one_by_one() {
        let r = robot("franka", ActionKind::EndEffectorDelta);
        let m2 = Mapping::builtin()
            .overlay(
                "[embodiments.franka.end_effector_delta]\nkeys = { w = \"none\", x = \"+z\" }\n",
                "mine.toml",
            )
            .unwrap();
        assert_eq!(m2.origin(), "mine.toml");
        let mut m = Mapper::new(&m2, "franka", &r.space, r.rate).unwrap();
        m.reset(&r.state);
        let t0 = Instant::now();
        assert_eq!(
            ee(&hold(&mut m, "w", 5, r.rate, t0)).0,
            [0.0; 3],
            "w unbound"
        );
        assert!(
            ee(&hold(&mut m, "x", 5, r.rate, t0)).0[2] > 0.0,
            "x bound to +z"
        );
        assert!(
            ee(&hold(&mut m, "s", 5, r.rate, t0)).0[0] > 0.0,
            "others kept"
        );
        // ur5 is untouched by a franka section.
        let r = robot("ur5", ActionKind::EndEffectorDelta);
        let mut m = Mapper::new(&m2, "ur5", &r.space, r.rate).unwrap();
        assert!(ee(&hold(&mut m, "w", 5, r.rate, t0)).0[0] < 0.0);
        // An embodiment without a section gets the kind's defaults.
        let mut m = Mapper::new(&m2, "someone-elses-arm", &r.space, r.rate).unwrap();
        assert!(ee(&hold(&mut m, "w", 5, r.rate, t0)).0[0] < 0.0);
        assert!(!m2.covers("someone-elses-arm", ActionKind::EndEffectorDelta));
    }

    #[test]
    fn malformed_spaces_and_rates_are_errors() {
        let space = ActionSpace {
            kind: ActionKind::EndEffectorDelta,
            low: vec![-1.0; 5],
            high: vec![1.0; 5],
            names: vec![],
        };
        let mapping = Mapping::builtin();
        assert!(Mapper::new(&mapping, "x", &space, 50.0).is_err());
        let space = ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![1.0],
            high: vec![-1.0],
            names: vec![],
        };
        assert!(Mapper::new(&mapping, "x", &space, 50.0).is_err());
        let ok = ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![-1.0],
            high: vec![1.0],
            names: vec![],
        };
        assert!(Mapper::new(&mapping, "x", &ok, 0.0).is_err());
        assert!(Mapper::new(&mapping, "x", &ok, f64::NAN).is_err());
        assert!(Mapper::new(&mapping, "x", &ok, 20.0).is_ok());
    }

    #[test]
    fn browser_codes_become_key_names() {
        let cases = [
            ("KeyW", Some("w")),
            ("KeyA", Some("a")),
            ("Digit3", Some("3")),
            ("Numpad7", Some("7")),
            ("ArrowUp", Some("up")),
            ("ArrowLeft", Some("left")),
            ("PageDown", Some("pagedown")),
            ("Space", Some("space")),
            ("Enter", Some("enter")),
            ("NumpadEnter", Some("enter")),
            ("Backspace", Some("backspace")),
            ("Escape", Some("esc")),
            ("BracketLeft", Some("[")),
            ("Equal", Some("=")),
            ("F5", Some("f5")),
            ("F13", None),
            ("ShiftLeft", None),
            ("Keyw", None),
            ("KeyAB", None),
            ("", None),
        ];
        for (code, want) in cases {
            assert_eq!(key_from_browser_code(code).as_deref(), want, "{code}");
        }
        // Every key the built-in file binds can be typed in a browser.
        let codes: Vec<String> = ('A'..='Z')
            .map(|c| format!("Key{c}"))
            .chain(('0'..='9').map(|c| format!("Digit{c}")))
            .chain(
                [
                    "ArrowUp",
                    "ArrowDown",
                    "ArrowLeft",
                    "ArrowRight",
                    "PageUp",
                    "PageDown",
                    "Home",
                    "End",
                    "Space",
                    "Enter",
                    "Tab",
                    "Backspace",
                    "Escape",
                    "BracketLeft",
                    "BracketRight",
                    "Comma",
                    "Period",
                    "Minus",
                    "Equal",
                ]
                .map(str::to_owned),
            )
            .collect();
        let typed: Vec<String> = codes
            .iter()
            .filter_map(|c| key_from_browser_code(c))
            .collect();
        let mapping = Mapping::builtin();
        for section in mapping.sections.values() {
            for key in section.keys.keys() {
                assert!(typed.contains(key), "{key} cannot be typed in a browser");
                assert!(is_key_name(key));
            }
        }
        for k in &typed {
            assert!(is_key_name(k), "{k}");
        }
        assert!(
            !is_key_name("f0") && !is_key_name("f13") && !is_key_name("ctrl") && !is_key_name("W")
        );
    }

    #[test]
    fn legends_show_only_what_the_space_moves() {
        let franka = mapper(robot("franka", ActionKind::EndEffectorDelta)).legend();
        assert!(
            franka
                .iter()
                .any(|(k, w)| k == "s,down/w,up" && w == "toward/away"),
            "{franka:?}"
        );
        assert!(franka.iter().any(|(_, w)| w == "up/down"), "{franka:?}");
        let planar = mapper(robot("planar2", ActionKind::EndEffectorDelta)).legend();
        assert!(
            !planar
                .iter()
                .any(|(_, w)| w == "up/down" || w.starts_with("roll")),
            "{planar:?}"
        );
        assert!(
            !planar.iter().any(|(_, w)| w.starts_with("gripper")),
            "{planar:?}"
        );
        let pendulum = mapper(robot("pendulum", ActionKind::JointEfforts)).legend();
        assert!(
            pendulum
                .iter()
                .any(|(k, w)| k == "a,left/d,right"
                    && w == "torque counter-clockwise/torque clockwise"),
            "{pendulum:?}"
        );
        let joints = mapper(robot("ur5", ActionKind::JointPositions)).legend();
        assert!(
            joints
                .iter()
                .any(|(_, w)| w.contains("select joint (now 1 shoulder_pan_joint)")),
            "{joints:?}"
        );
        let cartpole = mapper(robot("cartpole", ActionKind::Discrete { n: 2 })).pad_legend();
        assert!(
            cartpole
                .iter()
                .any(|(k, w)| k == "left_x" && w.starts_with("push cart right")),
            "{cartpole:?}"
        );
    }
}
