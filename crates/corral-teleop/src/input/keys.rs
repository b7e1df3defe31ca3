//! Key and gamepad names: the UI commands, the pad's buttons and axes, browser key codes.

/// Where the built-in mapping lives in the source tree (named in errors).
pub const BUILTIN_ORIGIN: &str = "config/teleop.toml";

/// The built-in mapping's text.
pub const BUILTIN_TOML: &str = include_str!("../../../../config/teleop.toml");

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

    pub(super) fn parse(s: &str) -> Option<UiCommand> {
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
