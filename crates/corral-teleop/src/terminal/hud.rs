//! The screen: the camera view as half-blocks and the HUD beside (or, on a narrow terminal,
//! above) it. Pure: renders a [`Frame`] into a ratatui buffer, so tests use `TestBackend`.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Wrap};

use super::image::HalfBlocks;
use crate::client::{Frame, Hud, Phase};

/// Width of the HUD column beside the image.
const HUD_WIDTH: u16 = 44;
/// Below this terminal width the HUD goes above the image.
const NARROW: u16 = 80;

/// What the terminal client knows besides the driver's frame.
#[derive(Debug, Clone, Default)]
pub struct Local {
    /// The terminal reports key releases (otherwise a held key is released by its timeout).
    pub release_events: bool,
    /// Key press → first frame showing it, median over the recent presses, milliseconds.
    pub key_to_frame_ms: Option<f64>,
    /// A gamepad is connected.
    pub gamepad: bool,
}

/// Draws the whole screen.
pub fn draw(f: &mut ratatui::Frame<'_>, frame: &Frame, local: &Local) {
    let area = f.area();
    let (image_area, hud_area) = if area.width >= NARROW {
        let [image, hud] =
            Layout::horizontal([Constraint::Min(10), Constraint::Length(HUD_WIDTH)]).areas(area);
        (image, hud)
    } else {
        let hud_height = (hud_lines(&frame.hud, local).len() as u16 + 2).min(area.height / 2 + 1);
        let [hud, image] =
            Layout::vertical([Constraint::Length(hud_height), Constraint::Min(0)]).areas(area);
        (image, hud)
    };
    draw_image(f, frame, image_area);
    let title = format!(" corral · {} ", frame.hud.operator_id);
    let hud = Paragraph::new(hud_lines(&frame.hud, local))
        .block(Block::default().borders(Borders::ALL).title(title))
        .wrap(Wrap { trim: false });
    f.render_widget(hud, hud_area);
}

fn draw_image(f: &mut ratatui::Frame<'_>, frame: &Frame, area: Rect) {
    let widget = frame
        .image_rgb
        .as_ref()
        .and_then(|(w, h, rgb)| HalfBlocks::new(*w, *h, rgb));
    match widget {
        Some(image) => f.render_widget(image, area),
        None => {
            let text = if frame.image.is_some() {
                "camera frame could not be decoded"
            } else {
                "no camera image"
            };
            let line = Line::from(Span::styled(text, Style::default().fg(Color::DarkGray)));
            let y = area.y + area.height / 2;
            f.render_widget(
                Paragraph::new(line).centered(),
                Rect::new(area.x, y, area.width, 1.min(area.height)),
            );
        }
    }
}

fn phase_label(phase: &Phase) -> (&'static str, Color) {
    match phase {
        Phase::Joining => ("JOINING", Color::Yellow),
        Phase::Ready => ("READY", Color::Cyan),
        Phase::Running => ("RECORDING", Color::Green),
        Phase::Paused => ("PAUSED", Color::Yellow),
        Phase::Closed => ("CLOSED", Color::DarkGray),
    }
}

/// `mm:ss.t` (or `h:mm:ss` past an hour).
pub(crate) fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0);
    if s >= 3600.0 {
        let t = s as u64;
        format!("{}:{:02}:{:02}", t / 3600, t / 60 % 60, t % 60)
    } else {
        let tenths = (s * 10.0).floor() as u64;
        format!(
            "{:02}:{:02}.{}",
            tenths / 600,
            tenths / 10 % 60,
            tenths % 10
        )
    }
}

fn hud_lines(hud: &Hud, local: &Local) -> Vec<Line<'static>> {
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let dim = Style::default().fg(Color::DarkGray);
    let mut lines = Vec::new();
    lines.push(Line::from(vec![
        Span::styled(hud.task_id.clone(), bold),
        Span::styled(format!(" on {}", hud.embodiment), dim),
    ]));
    if !hud.instruction.is_empty() {
        lines.push(Line::from(Span::styled(
            hud.instruction.clone(),
            Style::default()
                .fg(Color::White)
                .add_modifier(Modifier::BOLD),
        )));
    }
    lines.push(Line::default());
    let (phase, colour) = phase_label(&hud.phase);
    let mut l = vec![
        Span::styled(
            format!(" {phase} "),
            Style::default().fg(Color::Black).bg(colour),
        ),
        Span::raw(format!(
            "  episode {} · {} recorded",
            hud.episode_index, hud.episodes_recorded
        )),
    ];
    if hud.lockstep {
        l.push(Span::styled(" · lockstep", dim));
    }
    lines.push(Line::from(l));
    lines.push(Line::from(vec![
        Span::raw("time "),
        Span::styled(clock(hud.episode_time_s), bold),
        Span::raw(format!("  step {}", hud.step)),
    ]));
    if let Some(id) = &hud.episode_id {
        lines.push(Line::from(Span::styled(id.clone(), dim)));
    }
    if hud.success {
        lines.push(Line::from(Span::styled(
            "✔ SUCCESS",
            Style::default()
                .fg(Color::Green)
                .add_modifier(Modifier::BOLD),
        )));
    } else {
        lines.push(Line::from(Span::styled("· not yet successful", dim)));
    }
    if let Some(outcome) = &hud.last_outcome {
        lines.push(Line::from(format!("last episode: {outcome}")));
    }
    if let Some(reason) = &hud.stop_reason {
        lines.push(Line::from(Span::styled(
            format!("stopped: {reason}"),
            Style::default().fg(Color::Yellow),
        )));
    }
    lines.push(Line::default());
    if let Some(left) = hud.session_left_s {
        let style = if left < 60.0 {
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD)
        } else {
            Style::default()
        };
        lines.push(Line::from(Span::styled(
            format!("session left {}", clock(left)),
            style,
        )));
    }
    if let Some(warning) = &hud.warning {
        lines.push(Line::from(Span::styled(
            format!("⚠ {warning}"),
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD),
        )));
    }
    let rtt = match (hud.rtt_ms, hud.rtt_p50_ms) {
        (Some(now), Some(p50)) => format!("rtt {now:.1} ms (p50 {p50:.1})"),
        (Some(now), None) => format!("rtt {now:.1} ms"),
        _ => "rtt –".to_string(),
    };
    if hud.latency_warning {
        lines.push(Line::from(Span::styled(
            format!("⚠ HIGH LATENCY {rtt}"),
            Style::default()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        )));
    } else {
        lines.push(Line::from(rtt));
    }
    if let Some(k) = local.key_to_frame_ms {
        lines.push(Line::from(Span::styled(
            format!("key → frame {k:.1} ms"),
            dim,
        )));
    }
    if hud.clipped {
        lines.push(Line::from(Span::styled(
            "action clipped to the robot's limits",
            Style::default().fg(Color::Yellow),
        )));
    }
    lines.push(Line::default());
    lines.push(Line::from(Span::styled("keys", bold)));
    for (keys, what) in &hud.legend {
        lines.push(Line::from(vec![
            Span::styled(format!("{keys:>10} "), Style::default().fg(Color::Cyan)),
            Span::raw(what.clone()),
        ]));
    }
    let held = if local.release_events {
        "key releases reported"
    } else {
        "no key releases: hold = auto-repeat"
    };
    let pad = if local.gamepad { " · gamepad" } else { "" };
    lines.push(Line::from(Span::styled(format!("{held}{pad}"), dim)));
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    fn hud() -> Hud {
        Hud {
            operator_id: "alice".into(),
            task_id: "pendulum-swingup".into(),
            embodiment: "pendulum".into(),
            instruction: "Swing the pendulum up".into(),
            phase: Phase::Running,
            episode_id: Some("s1-e002".into()),
            episode_index: 2,
            episodes_recorded: 1,
            episode_time_s: 75.25,
            step: 1505,
            session_left_s: Some(30.0),
            warning: Some("break due in 5 min".into()),
            rtt_ms: Some(12.5),
            rtt_p50_ms: Some(11.0),
            legend: vec![("a/d".into(), "torque -/+".into())],
            ..Hud::default()
        }
    }

    fn frame(hud: Hud) -> Frame {
        Frame {
            hud,
            ..Frame::default()
        }
    }

    fn screen(frame: &Frame, w: u16, h: u16) -> (String, ratatui::buffer::Buffer) {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, frame, &Local::default())).unwrap();
        let buf = t.backend().buffer().clone();
        let text = (0..h)
            .map(|y| (0..w).map(|x| buf[(x, y)].symbol()).collect::<String>())
            .collect::<Vec<_>>()
            .join("\n");
        (text, buf)
    }

    #[test]
    fn the_hud_shows_instruction_episode_timer_session_and_warning() {
        let (text, _) = screen(&frame(hud()), 120, 40);
        for want in [
            "corral · alice",
            "pendulum-swingup",
            "Swing the pendulum up",
            "RECORDING",
            "episode 2 · 1 recorded",
            "01:15.2",
            "step 1505",
            "session left 00:30.0",
            "⚠ break due in 5 min",
            "rtt 12.5 ms (p50 11.0)",
            "a/d torque -/+",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
        assert!(!text.contains("HIGH LATENCY"), "{text}");
        assert!(!text.contains("✔"), "{text}");
    }

    #[test]
    fn latency_warning_and_success_are_visible_when_set() {
        let mut h = hud();
        h.latency_warning = true;
        h.rtt_ms = Some(180.0);
        h.success = true;
        let (text, buf) = screen(&frame(h), 120, 40);
        assert!(text.contains("⚠ HIGH LATENCY rtt 180.0 ms"), "{text}");
        assert!(text.contains("✔ SUCCESS"), "{text}");
        // The warning is red.
        let (x, y) = find(&text, "HIGH LATENCY");
        assert_eq!(buf[(x, y)].bg, Color::Red);
    }

    #[test]
    fn the_camera_image_fills_the_left_and_a_narrow_terminal_stacks() {
        let mut f = frame(hud());
        f.image_rgb = Some((2, 2, vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255]));
        let (_, buf) = screen(&f, 120, 40);
        // 76 × 40 cells for the image: a 2×2 image scales to 76 × 76 pixels = 38 rows, centred.
        assert_eq!(buf[(0, 1)].symbol(), "▀");
        assert_eq!(buf[(0, 1)].fg, Color::Rgb(255, 0, 0));
        assert_eq!(buf[(75, 38)].bg, Color::Rgb(255, 255, 255));
        let (text, _) = screen(&f, 60, 40);
        assert!(text.lines().take(3).any(|l| l.contains("pendulum-swingup")));
    }

    #[test]
    fn clock_formats() {
        assert_eq!(clock(0.0), "00:00.0");
        assert_eq!(clock(75.25), "01:15.2");
        assert_eq!(clock(3725.0), "1:02:05");
        assert_eq!(clock(-3.0), "00:00.0");
    }

    fn find(text: &str, needle: &str) -> (u16, u16) {
        for (y, line) in text.lines().enumerate() {
            if let Some(byte) = line.find(needle) {
                return (line[..byte].chars().count() as u16, y as u16);
            }
        }
        panic!("{needle} not on screen");
    }
}
