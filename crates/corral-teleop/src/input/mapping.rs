//! The mapping file (`config/teleop.toml` and files of its shape): parsing, layering and
//! resolution into a [`Mapping`], with errors that name the file and key.

#[allow(clippy::wildcard_imports)]
use super::*;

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
pub(super) enum Kind {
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

    pub(super) fn name(self) -> &'static str {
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

    pub(super) fn of(kind: ActionKind) -> Kind {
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
pub(super) const MAX_JOINTS: usize = 16;

/// What a motion binding moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(super) enum Axis {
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
    pub(super) fn token(self) -> String {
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
pub(super) enum Target {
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
pub(super) enum PadInput {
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

    pub(super) fn name(self) -> &'static str {
        match self {
            PadInput::Axis(i) => pad_axis::NAMES[i],
            PadInput::Button(i) => PadButton::ALL[i].name(),
        }
    }
}

/// One section (kind defaults, or those with an embodiment's entries on top), checked.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Section {
    pub(super) speeds: Speeds,
    pub(super) feel: Feel,
    pub(super) keys: BTreeMap<String, Target>,
    pub(super) pad: BTreeMap<PadInput, Target>,
    pub(super) labels: BTreeMap<String, String>,
}

/// Keyboard and gamepad bindings per action-space kind and embodiment, speeds and feel:
/// `config/teleop.toml` ([`Mapping::builtin`]) or a file of the same shape.
#[derive(Debug, Clone)]
pub struct Mapping {
    origin: String,
    raw: RawFile,
    /// Per (embodiment or "" for the kind default, kind): the resolved section.
    pub(super) sections: BTreeMap<(String, Kind), Section>,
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

    pub(super) fn section(&self, embodiment: &str, kind: ActionKind) -> Option<&Section> {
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
