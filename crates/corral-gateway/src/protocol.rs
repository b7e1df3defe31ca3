//! The page ↔ gateway protocol, pure (no I/O), so every rule is unit-tested.
//!
//! Browser → gateway: small JSON text messages, tagged by `t`:
//! - `{"t":"login","operator":"alice","token":"…"}` — first message of a connection;
//! - `{"t":"key","key":"KeyW","down":true,"id":7}` — a `KeyboardEvent.code` went down or up;
//!   `id` (optional) is echoed in the `acked` list of the first frame showing its effect;
//! - `{"t":"pad","axes":[lx,ly,rx,ry,lt,rt],"buttons":[0,5]}` — the browser Gamepad API's
//!   standard mapping: four stick axes in [-1, 1] (+1 = right / up), two triggers in [0, 1],
//!   the indices of the pressed buttons;
//! - `{"t":"cmd","cmd":"start"}` — an episode command (`start`, `discard`, `next`, `pause`,
//!   `quit`, `gripper`);
//! - `{"t":"release"}` — the page lost focus: release every key (the dead-man).
//!
//! Gateway → browser: one binary message per frame, `[u32 LE n][n bytes of JSON][image bytes]`
//! (the image exactly as the worker encoded it: no base64, no re-encoding), and text messages
//! `{"t":"error","message":…}` / `{"t":"end","message":…}` when the driver stops.

use corral_teleop::client::{Frame, Hud};
use corral_teleop::input::{PadButton, PadState, UiCommand};
use corral_wire::record::ImageEncoding;
use serde::Deserialize;
use serde_json::json;

use crate::GatewayError;

/// Longest text message accepted from a browser, bytes (a pad message is ~100).
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// One message from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "t", rename_all = "lowercase", deny_unknown_fields)]
pub enum BrowserMessage {
    /// Credentials, passed to the coordinator in the driver's `Join`.
    Login {
        /// Operator id.
        operator: String,
        /// Operator token.
        token: String,
    },
    /// A key event (`KeyboardEvent.code`).
    Key {
        /// The browser's code, e.g. `KeyW`, `ArrowUp`, `Space`.
        key: String,
        /// Pressed (true) or released.
        down: bool,
        /// Echoed in `acked` when a frame first shows its effect.
        #[serde(default)]
        id: Option<u64>,
    },
    /// Gamepad state (standard mapping).
    Pad {
        /// Left x, left y, right x, right y in [-1, 1] (+1 = right / up); left and right
        /// trigger in [0, 1].
        axes: Vec<f64>,
        /// Indices of the pressed buttons (standard mapping).
        #[serde(default)]
        buttons: Vec<u32>,
    },
    /// An episode command.
    Cmd {
        /// `start`, `discard`, `next`, `pause`, `quit` or `gripper`.
        cmd: String,
    },
    /// Release everything held (focus lost).
    Release,
}

/// Parses one text message from the page.
pub fn parse(text: &str) -> Result<BrowserMessage, GatewayError> {
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(GatewayError::BadMessage(format!(
            "{} bytes, more than {MAX_MESSAGE_BYTES}",
            text.len()
        )));
    }
    let message: BrowserMessage = serde_json::from_str(text)
        .map_err(|e| GatewayError::BadMessage(format!("{e} in {:?}", preview(text))))?;
    if let BrowserMessage::Login { operator, .. } = &message
        && operator.trim().is_empty()
    {
        return Err(GatewayError::BadMessage(
            "login without an operator id".into(),
        ));
    }
    Ok(message)
}

fn preview(text: &str) -> String {
    text.chars().take(80).collect()
}

/// An episode command by its page name.
pub fn command(name: &str) -> Result<UiCommand, GatewayError> {
    Ok(match name {
        "start" => UiCommand::Start,
        "discard" => UiCommand::Discard,
        "next" => UiCommand::Next,
        "pause" => UiCommand::Pause,
        "quit" => UiCommand::Quit,
        "gripper" => UiCommand::ToggleGripper,
        other => {
            return Err(GatewayError::BadMessage(format!(
                "unknown command {:?}",
                preview(other)
            )));
        }
    })
}

/// A pad message as the mapper's [`PadState`]: axes checked (six, finite) and clamped to their
/// ranges, standard button indices turned into button bits (the triggers, 6 and 7, arrive as
/// axes; unknown indices are ignored). The page sends the sticks' y up-positive, as the mapper
/// reads them (the Gamepad API reports them down-positive; the page negates them).
pub fn pad_state(axes: &[f64], buttons: &[u32]) -> Result<PadState, GatewayError> {
    if axes.len() != 6 {
        return Err(GatewayError::BadMessage(format!(
            "pad with {} axes, expected 6 (lx, ly, rx, ry, lt, rt)",
            axes.len()
        )));
    }
    if let Some(bad) = axes.iter().find(|a| !a.is_finite()) {
        return Err(GatewayError::BadMessage(format!("pad axis {bad}")));
    }
    let mut out = [0.0; 6];
    for (i, (o, a)) in out.iter_mut().zip(axes).enumerate() {
        *o = if i < 4 {
            a.clamp(-1.0, 1.0)
        } else {
            a.clamp(0.0, 1.0)
        };
    }
    let mut bits = 0u32;
    for &b in buttons {
        if let Some(button) = PadButton::from_standard_index(b as usize) {
            bits |= button.bit();
        }
    }
    Ok(PadState {
        axes: out,
        buttons: bits,
    })
}

/// The HUD as the page reads it: the driver's [`Hud`] as JSON (its field names are the page's
/// contract), with non-finite numbers as `null`.
pub fn hud_json(hud: &Hud) -> serde_json::Value {
    serde_json::to_value(hud).unwrap_or(serde_json::Value::Null)
}

/// How the page should read the image bytes after the JSON.
fn image_kind(encoding: ImageEncoding) -> &'static str {
    match encoding {
        ImageEncoding::PngRgb8 => "png",
        ImageEncoding::PngDepthMm16 => "png-depth",
        ImageEncoding::RawRgb8 => "rgb8",
    }
}

/// One frame as one binary WebSocket message: `[u32 LE n][n bytes of JSON][image bytes]`.
/// The JSON holds the HUD (`hud`), the highest input id whose effect the frame shows
/// (`acked`, or `null`), the frame's serial number and the image's camera, size and kind
/// (`png`, `png-depth` or `rgb8`; `null` without a camera).
pub fn encode_frame(frame: &Frame) -> Vec<u8> {
    let image = frame.image.as_ref().map(|i| {
        json!({
            "camera": i.camera,
            "width": i.width,
            "height": i.height,
            "kind": image_kind(i.encoding),
        })
    });
    let head = json!({
        "hud": hud_json(&frame.hud),
        "acked": frame.acked_input,
        "serial": frame.serial,
        "image": image,
    });
    // Serializing a `Value` of strings, numbers and arrays cannot fail.
    let head = serde_json::to_vec(&head).unwrap_or_else(|_| b"{}".to_vec());
    let bytes: &[u8] = frame.image.as_ref().map_or(&[], |i| &i.data);
    let mut out = Vec::with_capacity(4 + head.len() + bytes.len());
    out.extend_from_slice(&(head.len() as u32).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(bytes);
    out
}

/// Splits a binary frame message into its JSON head and image bytes (for Rust clients: the
/// tests and `bench teleop`).
pub fn decode_frame(message: &[u8]) -> Result<(serde_json::Value, &[u8]), GatewayError> {
    let Some((len, rest)) = message.split_first_chunk::<4>() else {
        return Err(GatewayError::BadFrame(format!(
            "{} bytes, shorter than the length prefix",
            message.len()
        )));
    };
    let len = u32::from_le_bytes(*len) as usize;
    if len > rest.len() {
        return Err(GatewayError::BadFrame(format!(
            "JSON length {len} past the end of a {}-byte message",
            message.len()
        )));
    }
    let (head, image) = rest.split_at(len);
    let head = serde_json::from_slice(head)
        .map_err(|e| GatewayError::BadFrame(format!("frame JSON: {e}")))?;
    Ok((head, image))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_message_kind() {
        assert_eq!(
            parse(r#"{"t":"login","operator":"alice","token":"x"}"#).unwrap(),
            BrowserMessage::Login {
                operator: "alice".into(),
                token: "x".into()
            }
        );
        assert_eq!(
            parse(r#"{"t":"key","key":"KeyW","down":true,"id":7}"#).unwrap(),
            BrowserMessage::Key {
                key: "KeyW".into(),
                down: true,
                id: Some(7)
            }
        );
        assert_eq!(
            parse(r#"{"t":"key","key":"KeyW","down":false}"#).unwrap(),
            BrowserMessage::Key {
                key: "KeyW".into(),
                down: false,
                id: None
            }
        );
        assert_eq!(
            parse(r#"{"t":"cmd","cmd":"next"}"#).unwrap(),
            BrowserMessage::Cmd { cmd: "next".into() }
        );
        assert_eq!(
            parse(r#"{"t":"release"}"#).unwrap(),
            BrowserMessage::Release
        );
        assert!(matches!(
            parse(r#"{"t":"pad","axes":[0,0,0,0,0,0],"buttons":[1]}"#).unwrap(),
            BrowserMessage::Pad { .. }
        ));
    }

    #[test]
    fn rejects_bad_messages_with_a_reason() {
        for bad in [
            "",
            "not json",
            r#"{"t":"fly"}"#,
            r#"{"t":"key","key":"KeyW"}"#,
            r#"{"t":"key","key":"KeyW","down":"yes"}"#,
            r#"{"t":"key","key":"KeyW","down":true,"extra":1}"#,
            r#"{"t":"login","operator":"  ","token":"x"}"#,
            r#"[1,2,3]"#,
        ] {
            let e = parse(bad).unwrap_err().to_string();
            assert!(e.starts_with("bad message from the browser"), "{bad}: {e}");
        }
        let huge = format!(r#"{{"t":"cmd","cmd":"{}"}}"#, "x".repeat(MAX_MESSAGE_BYTES));
        assert!(parse(&huge).unwrap_err().to_string().contains("more than"));
    }

    #[test]
    fn commands_by_name() {
        assert!(matches!(command("start").unwrap(), UiCommand::Start));
        assert!(matches!(command("discard").unwrap(), UiCommand::Discard));
        assert!(matches!(command("next").unwrap(), UiCommand::Next));
        assert!(matches!(command("pause").unwrap(), UiCommand::Pause));
        assert!(matches!(command("quit").unwrap(), UiCommand::Quit));
        assert!(matches!(
            command("gripper").unwrap(),
            UiCommand::ToggleGripper
        ));
        assert!(command("launch").is_err());
    }

    #[test]
    fn pad_axes_are_checked_and_clamped_and_buttons_become_bits() {
        let p = pad_state(&[2.0, -3.0, 0.5, -0.5, -1.0, 7.0], &[0, 9, 99]).unwrap();
        assert_eq!(p.axes, [1.0, -1.0, 0.5, -0.5, 0.0, 1.0]);
        assert_eq!(p.buttons, PadButton::South.bit() | PadButton::Start.bit());
        assert!(pad_state(&[0.0; 5], &[]).is_err());
        assert!(pad_state(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0], &[]).is_err());
    }

    #[test]
    fn frames_round_trip_with_the_image_bytes_untouched() {
        let mut frame = Frame::default();
        frame.hud.instruction = "swing the pendulum up".into();
        frame.hud.rtt_ms = Some(f64::NAN);
        frame.acked_input = Some(4);
        frame.hud.latency_threshold_ms = 100.0;
        frame.image = Some(corral_wire::record::CameraImage {
            camera: "front".into(),
            width: 2,
            height: 1,
            encoding: ImageEncoding::PngRgb8,
            data: vec![0x89, b'P', b'N', b'G', 0, 1, 2],
        });
        let bytes = encode_frame(&frame);
        let (head, image) = decode_frame(&bytes).unwrap();
        assert_eq!(image, &[0x89, b'P', b'N', b'G', 0, 1, 2]);
        assert_eq!(head["hud"]["instruction"], "swing the pendulum up");
        assert_eq!(head["hud"]["rtt_ms"], serde_json::Value::Null);
        assert_eq!(head["acked"], 4);
        assert_eq!(head["hud"]["phase"], "joining");
        assert_eq!(head["image"]["kind"], "png");
        assert_eq!(head["image"]["width"], 2);
        assert_eq!(head["hud"]["latency_threshold_ms"], 100.0);

        frame.image = None;
        let bytes = encode_frame(&frame);
        let (head, image) = decode_frame(&bytes).unwrap();
        assert!(image.is_empty());
        assert_eq!(head["image"], serde_json::Value::Null);
    }

    #[test]
    fn torn_frames_are_errors() {
        assert!(decode_frame(&[1, 0]).is_err());
        assert!(decode_frame(&[10, 0, 0, 0, b'{']).is_err());
        assert!(decode_frame(&[1, 0, 0, 0, b'{']).is_err());
    }
}
