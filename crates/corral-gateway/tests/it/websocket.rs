//! The gateway's HTTP assets and its WebSocket protocol, driven by the Rust probe against a
//! real system (router, coordinator, worker, archiver in-process): an operator logs in, drives
//! an episode with keys and ends it with `next`, and finds it in the archive under their id; a
//! wrong token is refused; messages that are not the protocol's are ignored without ending the
//! session; closing the tab ends the session and throws the running take away.

use std::net::SocketAddr;

use corral_gateway::GatewayConfig;
use corral_gateway::probe::Probe;
use corral_test_support::{LocalStack, within};
use corral_wire::record::EpisodeOutcome;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::common::{
    Gateway, episodes, frame, frame_where, gateway_config, notice, pushed_steps, stack_options,
    status,
};

/// One HTTP/1.1 GET on a fresh connection: (status code, lower-cased head, body).
async fn get(addr: SocketAddr, path: &str) -> (u16, String, String) {
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    let request = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).await.unwrap();
    let raw = String::from_utf8(raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").unwrap();
    let code = head.split(' ').nth(1).unwrap().parse().unwrap();
    (code, head.to_ascii_lowercase(), body.to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_and_its_assets_are_self_contained_under_a_strict_policy() {
    // No system behind it: serving the page needs none (a driver starts only at login).
    let bus = corral_bus::BusConfig::client(vec![corral_test_support::free_endpoint()]);
    let gateway = Gateway::start(GatewayConfig::new(
        bus,
        corral_teleop::input::Mapping::builtin(),
    ))
    .await;
    for (path, content_type, must_contain) in [
        ("/", "text/html", "login-form"),
        ("/app.js", "text/javascript", "getGamepads"),
        ("/style.css", "text/css", "#camera"),
    ] {
        let (code, head, body) = within(10, path, get(gateway.addr, path)).await;
        assert_eq!(code, 200, "{path}: {head}");
        assert!(
            head.contains(&format!("content-type: {content_type}")),
            "{head}"
        );
        assert!(
            head.contains("content-security-policy: default-src 'none'"),
            "{head}"
        );
        assert!(head.contains("x-content-type-options: nosniff"), "{head}");
        assert!(body.contains(must_contain), "{path} lacks {must_contain}");
        // Nothing from elsewhere: no external scripts, styles or fonts.
        assert!(
            !body.contains("http://") && !body.contains("https://"),
            "{path}"
        );
    }
    let (_, _, page) = get(gateway.addr, "/").await;
    assert!(page.contains(r#"src="app.js""#) && page.contains(r#"href="style.css""#));
    let (code, _, _) = get(gateway.addr, "/nope").await;
    assert_eq!(code, 404);
    // A plain GET on the WebSocket route is not an upgrade.
    let (code, _, _) = get(gateway.addr, "/ws").await;
    assert!(
        (400..500).contains(&code),
        "GET /ws without upgrade: {code}"
    );
    gateway.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_drives_an_episode_through_the_gateway_into_the_archive() {
    let dir = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(stack_options(dir.path(), 1)).await;
    let gateway = Gateway::start(gateway_config(&stack)).await;
    let mut probe = Probe::connect(&gateway.ws_url()).await.unwrap();
    probe.login("alice", "alice-token").await.unwrap();

    let ready = frame_where(&mut probe, "the session's first frame", |h| {
        h["hud"]["phase"] == "ready"
    })
    .await;
    assert_eq!(ready["hud"]["operator_id"], "alice");
    assert_eq!(ready["hud"]["task_id"], "pendulum-swingup");
    let legend = ready["hud"]["legend"].as_array().unwrap();
    assert!(
        legend
            .iter()
            .any(|row| row[1].as_str().unwrap().contains("torque")),
        "the pendulum's key legend: {legend:?}"
    );

    probe.command("start").await.unwrap();
    let running = frame_where(&mut probe, "the episode running", |h| {
        h["hud"]["phase"] == "running" && h["hud"]["step"].as_u64() >= Some(1)
    })
    .await;
    let instruction = running["hud"]["instruction"].as_str().unwrap().to_string();
    assert!(!instruction.is_empty());

    // The frames carry the worker's PNG as is.
    let (head, image) = frame(&mut probe).await;
    assert_eq!(head["image"]["kind"], "png");
    assert!(
        image.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{:?}",
        &image[..8.min(image.len())]
    );
    let (w, h) = (
        head["image"]["width"].as_u64().unwrap(),
        head["image"]["height"].as_u64().unwrap(),
    );
    assert!(w > 0 && h > 0);

    // Hold a motion key for a while (real press and release, as a browser sends them).
    probe.key("ArrowLeft", true, 1).await.unwrap();
    let pressed = frame_where(&mut probe, "the press acknowledged", |h| {
        h["acked"].as_u64() >= Some(1)
    })
    .await;
    let from = pressed["hud"]["step"].as_u64().unwrap();
    frame_where(&mut probe, "ten steps with the key held", |h| {
        h["hud"]["step"].as_u64().unwrap_or(0) >= from + 10
    })
    .await;
    probe.key("ArrowLeft", false, 2).await.unwrap();
    frame_where(&mut probe, "the release acknowledged", |h| {
        h["acked"].as_u64() >= Some(2)
    })
    .await;
    // `n` is "next": end the take now; the worker records it.
    probe.key("KeyN", true, 3).await.unwrap();
    probe.key("KeyN", false, 4).await.unwrap();
    let ended = frame_where(&mut probe, "the take recorded", |h| {
        h["hud"]["episodes_recorded"] == 1
    })
    .await;
    assert!(ended["hud"]["last_outcome"].is_string());
    // One episode per session and the plan is then complete: the driver ends, and says so.
    let (kind, message) = notice(&mut probe).await;
    assert_eq!(kind, "end", "{message}");

    stack.wait_committed(1, 30).await;
    gateway.stop().await;
    within(30, "stack shutdown", stack.stop()).await;
    let records = episodes(dir.path());
    assert_eq!(records.len(), 1);
    let meta = &records[0].meta;
    assert_eq!(meta.operator_id, "alice");
    assert_eq!(meta.instruction, instruction);
    assert_ne!(meta.outcome, EpisodeOutcome::Aborted);
    // The held key drove the robot for at least the ten steps it was held.
    assert!(
        pushed_steps(&records[0]) >= 10,
        "{} steps pushed",
        pushed_steps(&records[0])
    );
    // And the motion stopped once released: the last steps ran without effort.
    let last = records[0].steps.last().unwrap();
    assert!(
        last.action_executed.iter().all(|a| a.abs() < 1e-9),
        "{last:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refusals_bad_messages_and_a_closed_tab() {
    let dir = tempfile::tempdir().unwrap();
    let stack = LocalStack::start(stack_options(dir.path(), 2)).await;
    let gateway = Gateway::start(gateway_config(&stack)).await;

    // Not a login first: said, and the connection waits for one. Then a wrong token: the
    // coordinator refuses it, and the page is told.
    let mut probe = Probe::connect(&gateway.ws_url()).await.unwrap();
    probe.send_text("hello".into()).await.unwrap();
    let (kind, message) = notice(&mut probe).await;
    assert_eq!(kind, "error");
    assert!(message.contains("bad message"), "{message}");
    probe.login("bob", "not-bobs-token").await.unwrap();
    let (kind, message) = notice(&mut probe).await;
    assert_eq!(kind, "error");
    assert!(message.contains("refused"), "{message}");

    // Logged in, every malformed or unknown message is ignored and the session goes on.
    let mut probe = Probe::connect(&gateway.ws_url()).await.unwrap();
    probe.login("alice", "alice-token").await.unwrap();
    frame_where(&mut probe, "ready", |h| h["hud"]["phase"] == "ready").await;
    for bad in [
        "{}",
        "[]",
        r#"{"t":"key","key":"KeyW"}"#,
        r#"{"t":"key","key":"MediaPlayPause","down":true}"#,
        r#"{"t":"pad","axes":[1,2],"buttons":[]}"#,
        r#"{"t":"pad","axes":[0,0,0,0,0,1e999],"buttons":[]}"#,
        r#"{"t":"cmd","cmd":"self-destruct"}"#,
        r#"{"t":"login","operator":"mallory","token":"x"}"#,
    ] {
        probe.send_text(bad.into()).await.unwrap();
    }
    let mut again = Probe::connect(&gateway.ws_url()).await.unwrap();
    again.send_text("x".repeat(64 * 1024)).await.ok();
    // (An oversized message closes only that connection.)
    drop(again);
    probe.command("start").await.unwrap();
    let running = frame_where(&mut probe, "running after the bad messages", |h| {
        h["hud"]["phase"] == "running" && h["hud"]["step"].as_u64() >= Some(2)
    })
    .await;
    assert_eq!(running["hud"]["operator_id"], "alice");
    let listed = status(&stack).await;
    let alice = listed
        .operators
        .iter()
        .find(|o| o.operator_id == "alice")
        .unwrap();
    assert_eq!(alice.state, "in_session");

    // The tab closes mid-take: the session ends (the take is thrown away, nothing counts).
    probe.close().await.unwrap();
    within(30, "alice's session to end", async {
        loop {
            let s = status(&stack).await;
            if s.operators
                .iter()
                .any(|o| o.operator_id == "alice" && o.state != "in_session")
            {
                return s;
            }
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
        }
    })
    .await;
    gateway.stop().await;
    let report = within(30, "stack shutdown", stack.stop()).await;
    assert_eq!(report.progress.total_committed(), 0);
    assert!(episodes(dir.path()).is_empty());
}
