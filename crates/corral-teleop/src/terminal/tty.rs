//! Terminal setup and teardown. Whatever happens — a normal quit, an error, a panic on any
//! thread — the terminal is given back as it was found: main screen, cooked mode, cursor shown,
//! keyboard enhancement popped.

use std::io::{self, Write};
use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};

use ratatui::crossterm::event::{
    KeyboardEnhancementFlags, PopKeyboardEnhancementFlags, PushKeyboardEnhancementFlags,
};
use ratatui::crossterm::{cursor, execute, terminal};

/// Whether the terminal is currently set up by us (so that the panic hook and the guard restore
/// it exactly once).
static ACTIVE: AtomicBool = AtomicBool::new(false);
/// Whether we pushed keyboard enhancement flags (to pop them on restore).
static ENHANCED: AtomicBool = AtomicBool::new(false);
static HOOK: Once = Once::new();

/// The terminal in raw mode on the alternate screen, restored on drop.
#[derive(Debug)]
pub struct TtyGuard {
    /// Whether the terminal reports key releases (kitty keyboard protocol accepted).
    pub release_events: bool,
}

impl TtyGuard {
    /// Raw mode, alternate screen, hidden cursor, and — where the terminal supports the kitty
    /// keyboard protocol — press/repeat/release reporting. Restores what it did if a step fails.
    pub fn enter() -> io::Result<TtyGuard> {
        install_panic_hook();
        terminal::enable_raw_mode()?;
        ACTIVE.store(true, Ordering::SeqCst);
        let setup = (|| {
            let mut out = io::stdout();
            execute!(out, terminal::EnterAlternateScreen, cursor::Hide)?;
            // The query answers quickly on terminals that do not know the protocol too: it is
            // paired with a primary device attributes request every terminal answers.
            let release_events = terminal::supports_keyboard_enhancement().unwrap_or(false);
            if release_events {
                execute!(
                    out,
                    PushKeyboardEnhancementFlags(
                        KeyboardEnhancementFlags::DISAMBIGUATE_ESCAPE_CODES
                            | KeyboardEnhancementFlags::REPORT_EVENT_TYPES
                            | KeyboardEnhancementFlags::REPORT_ALL_KEYS_AS_ESCAPE_CODES
                    )
                )?;
                ENHANCED.store(true, Ordering::SeqCst);
            }
            Ok(release_events)
        })();
        match setup {
            Ok(release_events) => Ok(TtyGuard { release_events }),
            Err(e) => {
                restore();
                Err(e)
            }
        }
    }
}

impl Drop for TtyGuard {
    fn drop(&mut self) {
        restore();
    }
}

/// Gives the terminal back (idempotent; errors are ignored: there is nothing better to do with
/// a terminal that cannot be written to).
pub fn restore() {
    if !ACTIVE.swap(false, Ordering::SeqCst) {
        return;
    }
    let mut out = io::stdout();
    if ENHANCED.swap(false, Ordering::SeqCst) {
        let _ = execute!(out, PopKeyboardEnhancementFlags);
    }
    let _ = execute!(out, terminal::LeaveAlternateScreen, cursor::Show);
    let _ = terminal::disable_raw_mode();
    let _ = out.flush();
}

/// Restores the terminal before the default hook prints a panic, so the message is readable
/// and the shell usable.
fn install_panic_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore();
            previous(info);
        }));
    });
}
