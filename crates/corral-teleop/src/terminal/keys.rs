//! crossterm key events → the canonical key names the mapping speaks (see `input/keys.rs`).

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

/// What a terminal key event means to the client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyAction {
    /// A key went down (or auto-repeated: `down` true) or up, by canonical name.
    Key {
        /// Canonical key name, e.g. `w`, `up`, `space`.
        key: String,
        /// Down (press or repeat) or up (release).
        down: bool,
    },
    /// Ctrl-C: in raw mode the terminal sends no SIGINT, so the client asks the driver to quit
    /// (a second one quits without waiting for it).
    Interrupt,
}

/// Converts a crossterm key event. `None` for keys the mapping has no name for (modifier keys
/// on their own, media keys, F-keys past 12) and for key chords with Ctrl or Alt other than
/// Ctrl-C, so that a terminal shortcut never drives the robot.
pub fn key_action(event: &KeyEvent) -> Option<KeyAction> {
    let ctrl = event.modifiers.contains(KeyModifiers::CONTROL);
    if ctrl && matches!(event.code, KeyCode::Char('c' | 'C')) {
        return (event.kind != KeyEventKind::Release).then_some(KeyAction::Interrupt);
    }
    if ctrl || event.modifiers.contains(KeyModifiers::ALT) {
        return None;
    }
    let key = key_name(event.code)?;
    Some(KeyAction::Key {
        key,
        down: event.kind != KeyEventKind::Release,
    })
}

/// The canonical name of a key code: lowercase letters and digits, `up` `down` `left` `right`,
/// `pageup` `pagedown` `home` `end` `insert` `delete`, `space` `enter` `tab` `backspace` `esc`,
/// `f1`..`f12`, and the punctuation keys as themselves (`[`, `]`, `,`, `.`, `-`, `=`, `;`, `'`,
/// `/`, `\\`, `` ` ``); shifted punctuation (`!`, `{` …) has no name of its own.
/// Shifted letters name the letter (`W` → `w`): the mapping binds keys, not characters.
pub fn key_name(code: KeyCode) -> Option<String> {
    let name = match code {
        KeyCode::Char(' ') => "space",
        KeyCode::Char(c) if c.is_ascii_alphanumeric() => {
            return Some(c.to_ascii_lowercase().into());
        }
        KeyCode::Char(c) if c.is_ascii_punctuation() => {
            let name = String::from(c);
            return crate::input::is_key_name(&name).then_some(name);
        }
        KeyCode::Up => "up",
        KeyCode::Down => "down",
        KeyCode::Left => "left",
        KeyCode::Right => "right",
        KeyCode::PageUp => "pageup",
        KeyCode::PageDown => "pagedown",
        KeyCode::Home => "home",
        KeyCode::End => "end",
        KeyCode::Insert => "insert",
        KeyCode::Delete => "delete",
        KeyCode::Enter => "enter",
        KeyCode::Tab | KeyCode::BackTab => "tab",
        KeyCode::Backspace => "backspace",
        KeyCode::Esc => "esc",
        KeyCode::F(n @ 1..=12) => return Some(format!("f{n}")),
        _ => return None,
    };
    Some(name.into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::crossterm::event::KeyEventState;

    fn ev(code: KeyCode, modifiers: KeyModifiers, kind: KeyEventKind) -> KeyEvent {
        KeyEvent {
            code,
            modifiers,
            kind,
            state: KeyEventState::NONE,
        }
    }

    fn press(code: KeyCode) -> Option<KeyAction> {
        key_action(&ev(code, KeyModifiers::NONE, KeyEventKind::Press))
    }

    fn key(name: &str, down: bool) -> Option<KeyAction> {
        Some(KeyAction::Key {
            key: name.into(),
            down,
        })
    }

    #[test]
    fn letters_digits_and_punctuation_keep_their_names() {
        assert_eq!(press(KeyCode::Char('w')), key("w", true));
        assert_eq!(press(KeyCode::Char('7')), key("7", true));
        for c in ['[', ']', ',', '.', '-', '='] {
            assert_eq!(press(KeyCode::Char(c)), key(&c.to_string(), true));
        }
        // Shift names the key, not the character.
        assert_eq!(
            key_action(&ev(
                KeyCode::Char('W'),
                KeyModifiers::SHIFT,
                KeyEventKind::Press
            )),
            key("w", true)
        );
    }

    #[test]
    fn named_keys_use_the_canonical_names() {
        let cases = [
            (KeyCode::Char(' '), "space"),
            (KeyCode::Up, "up"),
            (KeyCode::Down, "down"),
            (KeyCode::Left, "left"),
            (KeyCode::Right, "right"),
            (KeyCode::PageUp, "pageup"),
            (KeyCode::PageDown, "pagedown"),
            (KeyCode::Home, "home"),
            (KeyCode::End, "end"),
            (KeyCode::Enter, "enter"),
            (KeyCode::Tab, "tab"),
            (KeyCode::Backspace, "backspace"),
            (KeyCode::Esc, "esc"),
            (KeyCode::F(5), "f5"),
        ];
        for (code, name) in cases {
            assert_eq!(press(code), key(name, true), "{code:?}");
        }
        assert_eq!(press(KeyCode::F(13)), None);
        assert_eq!(press(KeyCode::Null), None);
        assert_eq!(press(KeyCode::Char('é')), None);
        assert_eq!(press(KeyCode::Char('!')), None);
        // Every name produced is one the mapping accepts.
        for c in (' '..='~').chain(['\u{e9}']) {
            if let Some(KeyAction::Key { key, .. }) = press(KeyCode::Char(c)) {
                assert!(crate::input::is_key_name(&key), "{c:?} -> {key:?}");
            }
        }
    }

    #[test]
    fn releases_are_up_and_repeats_are_down() {
        let up = ev(
            KeyCode::Char('a'),
            KeyModifiers::NONE,
            KeyEventKind::Release,
        );
        assert_eq!(key_action(&up), key("a", false));
        let rep = ev(KeyCode::Left, KeyModifiers::NONE, KeyEventKind::Repeat);
        assert_eq!(key_action(&rep), key("left", true));
    }

    #[test]
    fn ctrl_c_interrupts_and_other_chords_are_ignored() {
        let c = ev(
            KeyCode::Char('c'),
            KeyModifiers::CONTROL,
            KeyEventKind::Press,
        );
        assert_eq!(key_action(&c), Some(KeyAction::Interrupt));
        let c_up = ev(
            KeyCode::Char('c'),
            KeyModifiers::CONTROL,
            KeyEventKind::Release,
        );
        assert_eq!(key_action(&c_up), None);
        let ctrl_w = ev(
            KeyCode::Char('w'),
            KeyModifiers::CONTROL,
            KeyEventKind::Press,
        );
        assert_eq!(key_action(&ctrl_w), None);
        let alt_w = ev(KeyCode::Char('w'), KeyModifiers::ALT, KeyEventKind::Press);
        assert_eq!(key_action(&alt_w), None);
    }
}
