//! Gamepads: a thread running gilrs's event loop that hands every change of the active pad's
//! state to a callback as a [`PadState`] (what [`crate::input::Mapper::pad`] maps to actions).
//!
//! The active pad is the one that produced the latest event, so any connected pad can take
//! over. With no pad connected the thread waits idle for one (pads are hot-plugged); a pad
//! that disconnects reports a neutral state (sticks centred, nothing pressed), so motion stops.
//! Behind the cargo feature `gamepad` (default on; on Linux gilrs needs `libudev-dev` and
//! `pkg-config` to build); without it [`spawn`] is an error saying so.
//!
//! ```no_run
//! let pads = corral_teleop::gamepad::spawn(|pad| println!("{pad:?}")).unwrap();
//! println!("{} gamepad(s) connected", pads.connected().len());
//! pads.stop();
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::TeleopError;
use crate::input::PadState;

/// The running gamepad thread; stopped by [`GamepadThread::stop`] or when dropped.
#[derive(Debug)]
pub struct GamepadThread {
    stop: Arc<AtomicBool>,
    connected: Arc<Mutex<Vec<String>>>,
    handle: Option<JoinHandle<()>>,
}

impl GamepadThread {
    /// Names of the gamepads connected now (empty: the thread waits for one).
    pub fn connected(&self) -> Vec<String> {
        self.connected
            .lock()
            .map(|c| c.clone())
            .unwrap_or_else(|e| e.into_inner().clone())
    }

    /// Stops the thread and waits for it (at most one poll interval, 50 ms).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            // A panic inside gilrs stays in its thread: the UI goes on without a pad.
            let _ = h.join();
        }
    }
}

impl Drop for GamepadThread {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Starts the gamepad thread: `on_pad` gets the active pad's state on every change. Errors
/// when gamepads cannot be read on this system (no gilrs backend, no udev) or the crate was
/// built without the `gamepad` feature; with no pad connected it runs idle.
pub fn spawn(on_pad: impl FnMut(PadState) + Send + 'static) -> Result<GamepadThread, TeleopError> {
    imp::spawn(on_pad)
}

#[cfg(feature = "gamepad")]
mod imp {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex, mpsc};
    use std::time::Duration;

    use gilrs::{Axis, Button, EventType, Gamepad, GamepadId, Gilrs};

    use super::GamepadThread;
    use crate::TeleopError;
    use crate::input::{PadButton, PadState, pad_axis};

    const POLL: Duration = Duration::from_millis(50);

    pub(super) fn spawn(
        mut on_pad: impl FnMut(PadState) + Send + 'static,
    ) -> Result<GamepadThread, TeleopError> {
        let stop = Arc::new(AtomicBool::new(false));
        let connected = Arc::new(Mutex::new(Vec::new()));
        let (ready_tx, ready_rx) = mpsc::sync_channel::<Result<(), String>>(1);
        let (stop_t, connected_t) = (stop.clone(), connected.clone());
        let handle = std::thread::Builder::new()
            .name("gamepad".to_owned())
            .spawn(move || {
                // Gilrs is created on its own thread: it is not `Send` on every platform.
                let mut gilrs = match Gilrs::new() {
                    Ok(g) => g,
                    Err(gilrs::Error::NotImplemented(_)) => {
                        let _ = ready_tx
                            .send(Err("gamepads are not supported on this platform".to_owned()));
                        return;
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                set_connected(&connected_t, &gilrs);
                let _ = ready_tx.send(Ok(()));
                let mut active: Option<GamepadId> = gilrs.gamepads().next().map(|(id, _)| id);
                let mut last = PadState::default();
                while !stop_t.load(Ordering::Relaxed) {
                    let Some(event) = gilrs.next_event_blocking(Some(POLL)) else {
                        continue;
                    };
                    let state = match event.event {
                        EventType::Connected => {
                            set_connected(&connected_t, &gilrs);
                            active = Some(event.id);
                            pad_state(&gilrs.gamepad(event.id))
                        }
                        EventType::Disconnected => {
                            set_connected(&connected_t, &gilrs);
                            if active != Some(event.id) {
                                continue;
                            }
                            active = gilrs.gamepads().next().map(|(id, _)| id);
                            active
                                .map_or_else(PadState::default, |id| pad_state(&gilrs.gamepad(id)))
                        }
                        _ => {
                            active = Some(event.id);
                            pad_state(&gilrs.gamepad(event.id))
                        }
                    };
                    if state != last {
                        last = state;
                        on_pad(state);
                    }
                }
            })
            .map_err(|e| TeleopError::Protocol(format!("cannot start the gamepad thread: {e}")))?;
        let thread = GamepadThread {
            stop,
            connected,
            handle: Some(handle),
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(thread),
            Ok(Err(reason)) => Err(TeleopError::Protocol(format!("no gamepad input: {reason}"))),
            Err(_) => Err(TeleopError::Protocol(
                "no gamepad input: the gamepad thread ended while starting".to_owned(),
            )),
        }
    }

    fn set_connected(connected: &Mutex<Vec<String>>, gilrs: &Gilrs) {
        let names: Vec<String> = gilrs.gamepads().map(|(_, g)| g.name().to_owned()).collect();
        match connected.lock() {
            Ok(mut c) => *c = names,
            Err(e) => *e.into_inner() = names,
        }
    }

    fn button(b: PadButton) -> Button {
        match b {
            PadButton::South => Button::South,
            PadButton::East => Button::East,
            PadButton::North => Button::North,
            PadButton::West => Button::West,
            PadButton::LeftBumper => Button::LeftTrigger,
            PadButton::RightBumper => Button::RightTrigger,
            PadButton::Select => Button::Select,
            PadButton::Start => Button::Start,
            PadButton::Mode => Button::Mode,
            PadButton::LeftStick => Button::LeftThumb,
            PadButton::RightStick => Button::RightThumb,
            PadButton::DPadUp => Button::DPadUp,
            PadButton::DPadDown => Button::DPadDown,
            PadButton::DPadLeft => Button::DPadLeft,
            PadButton::DPadRight => Button::DPadRight,
        }
    }

    /// The pad's whole state (gilrs: sticks -1..1 with +y up, analog triggers as the value of
    /// `LeftTrigger2` / `RightTrigger2`).
    fn pad_state(pad: &Gamepad<'_>) -> PadState {
        let mut axes = [0.0; 6];
        axes[pad_axis::LEFT_X] = f64::from(pad.value(Axis::LeftStickX));
        axes[pad_axis::LEFT_Y] = f64::from(pad.value(Axis::LeftStickY));
        axes[pad_axis::RIGHT_X] = f64::from(pad.value(Axis::RightStickX));
        axes[pad_axis::RIGHT_Y] = f64::from(pad.value(Axis::RightStickY));
        let trigger = |b: Button| pad.button_data(b).map_or(0.0, |d| f64::from(d.value()));
        axes[pad_axis::LEFT_TRIGGER] = trigger(Button::LeftTrigger2);
        axes[pad_axis::RIGHT_TRIGGER] = trigger(Button::RightTrigger2);
        let buttons = PadButton::ALL
            .iter()
            .filter(|b| pad.is_pressed(button(**b)))
            .fold(0, |acc, b| acc | b.bit());
        PadState { axes, buttons }
    }
}

#[cfg(not(feature = "gamepad"))]
mod imp {
    use super::GamepadThread;
    use crate::TeleopError;
    use crate::input::PadState;

    pub(super) fn spawn(
        _on_pad: impl FnMut(PadState) + Send + 'static,
    ) -> Result<GamepadThread, TeleopError> {
        Err(TeleopError::Protocol(
            "no gamepad input: corral was built without the `gamepad` feature".to_owned(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::time::Duration;

    /// No gamepad on a build machine: `spawn` either reports clearly why pads cannot be read or
    /// runs idle (and stops when asked), but never panics or blocks.
    #[test]
    fn spawn_without_a_pad_errors_or_idles_and_stops() {
        let (tx, rx) = mpsc::channel();
        match super::spawn(move |pad| {
            let _ = tx.send(pad);
        }) {
            Ok(thread) => {
                let names = thread.connected();
                let started = std::time::Instant::now();
                thread.stop();
                assert!(
                    started.elapsed() < Duration::from_secs(2),
                    "stop took too long"
                );
                if names.is_empty() {
                    assert!(rx.try_recv().is_err(), "no pad, yet a state arrived");
                }
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with("no gamepad input: "), "{msg}");
            }
        }
    }
}
