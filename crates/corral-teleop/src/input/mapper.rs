//! The mapper: one session's action space driven from keys and the pad (see the module docs
//! of [`super`]).

#[allow(clippy::wildcard_imports)]
use super::*;

/// The shape of the action space, as the mapper drives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Layout {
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

    pub(super) fn has_gripper(self) -> bool {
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
    pub(super) layout: Layout,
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
        let payload = match self.layout {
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
        let clipped = self.space.clip(&payload, Unclippable::Neutral);
        self.clipped = clipped.clipped() || pushed_at_limit;
        clipped.action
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
