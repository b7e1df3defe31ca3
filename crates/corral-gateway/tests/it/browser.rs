//! A real episode from headless Chromium: the page served by the gateway, an operator logging
//! in with the form, starting with Enter, holding the arrow keys through WebDriver key actions
//! (real presses and releases), ending the take with `n`; then the episode is in the archive,
//! tagged with that operator, with the instruction the HUD showed.
//!
//! Needs the Debian packages `chromium` and `chromium-driver`. Without them the test prints
//! why and passes, unless `CORRAL_REQUIRE_BROWSER=1` (set by `.ci/run`) makes it fail.

use std::time::Duration;

use corral_test_support::{LocalStack, within};
use corral_wire::record::EpisodeOutcome;
use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::key::Key;
use fantoccini::{Client, Locator};

use crate::common::{Gateway, episodes, gateway_config, pushed_steps, stack_options};

type Checked<T = ()> = Result<T, String>;

/// Waits until an element matching the XPath `xpath` is on the page.
async fn wait_for(client: &Client, xpath: &str, what: &str, secs: u64) -> Checked {
    client
        .wait()
        .at_most(Duration::from_secs(secs))
        .every(Duration::from_millis(100))
        .for_element(Locator::XPath(xpath))
        .await
        .map(|_| ())
        .map_err(|e| format!("the page never showed {what} ({xpath}): {e}"))
}

async fn text(client: &Client, id: &str) -> Checked<String> {
    client
        .find(Locator::Id(id))
        .await
        .map_err(|e| format!("no #{id}: {e}"))?
        .text()
        .await
        .map_err(|e| format!("#{id}: {e}"))
}

/// Holds `key` for `ms` milliseconds: one key-down, a pause, one key-up.
async fn hold(client: &Client, key: char, ms: u64) -> Checked {
    let actions = KeyActions::new("keyboard".into())
        .then(KeyAction::Down { value: key })
        .pause(Duration::from_millis(ms))
        .then(KeyAction::Up { value: key });
    client
        .perform_actions(actions)
        .await
        .map_err(|e| format!("holding {key:?}: {e}"))
}

/// What the page showed.
struct Shown {
    instruction: String,
    key_latency: String,
}

async fn drive_page(client: &Client, url: &str) -> Checked<Shown> {
    client
        .goto(url)
        .await
        .map_err(|e| format!("loading the page: {e}"))?;
    let title = client.title().await.map_err(|e| e.to_string())?;
    if title != "corral teleop" {
        return Err(format!("title: {title}"));
    }
    let form = |id: &'static str| async move {
        client
            .find(Locator::Id(id))
            .await
            .map_err(|e| format!("no #{id}: {e}"))
    };
    form("operator")
        .await?
        .send_keys("alice")
        .await
        .map_err(|e| e.to_string())?;
    form("token")
        .await?
        .send_keys("alice-token")
        .await
        .map_err(|e| e.to_string())?;
    form("login-button")
        .await?
        .click()
        .await
        .map_err(|e| e.to_string())?;
    wait_for(
        client,
        "//body[@data-phase='ready']",
        "the session ready",
        30,
    )
    .await?;
    let operator = text(client, "operator-id").await?;
    if operator != "alice" {
        return Err(format!("HUD operator: {operator:?}"));
    }
    let legend = client
        .find_all(Locator::Css("#legend tbody tr"))
        .await
        .map_err(|e| e.to_string())?;
    if legend.is_empty() {
        return Err("no key legend".into());
    }

    // Enter is "start".
    hold(client, char::from(Key::Enter), 50).await?;
    wait_for(
        client,
        "//body[@data-phase='running']",
        "the episode running",
        20,
    )
    .await?;
    wait_for(
        client,
        "//p[@id='instruction' and string-length(text()) > 0]",
        "the instruction",
        10,
    )
    .await?;
    let instruction = text(client, "instruction").await?;
    // A camera frame was drawn into the canvas at the image's size.
    let canvas_width = client
        .find(Locator::Id("camera"))
        .await
        .map_err(|e| e.to_string())?
        .attr("width")
        .await
        .map_err(|e| e.to_string())?;
    if canvas_width.as_deref().is_none_or(|w| w == "0") {
        return Err(format!("camera canvas width {canvas_width:?}"));
    }

    // Swing: left, right, left (real presses and releases).
    hold(client, char::from(Key::Left), 1200).await?;
    hold(client, char::from(Key::Right), 800).await?;
    hold(client, char::from(Key::Left), 600).await?;
    wait_for(
        client,
        "//dd[@id='key-latency' and contains(text(), 'ms')]",
        "the key → frame latency",
        10,
    )
    .await?;
    let key_latency = text(client, "key-latency").await?;
    // `n` is "next": the take ends now and is recorded. The plan then holds no more work:
    // the page says the session is over.
    hold(client, 'n', 50).await?;
    wait_for(
        client,
        "//p[@id='connection' and text()='the session is over']",
        "the end of the session",
        60,
    )
    .await?;
    let recorded = text(client, "episode").await?;
    if !recorded.contains("1 recorded") {
        return Err(format!("HUD episode count: {recorded:?}"));
    }
    Ok(Shown {
        instruction,
        key_latency,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn headless_chromium_collects_an_episode_tagged_with_its_operator() {
    let (chromium, driver) = match corral_test_support::browser::find() {
        Ok(found) => found,
        Err(why) => {
            if std::env::var("CORRAL_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
                panic!("CORRAL_REQUIRE_BROWSER=1 but the browser test cannot run: {why}");
            }
            eprintln!("skipping the headless Chromium teleop test: {why}");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let mut stack = LocalStack::start(stack_options(dir.path(), 1)).await;
    let gateway = Gateway::start(gateway_config(&stack)).await;
    let (mut chromedriver, webdriver_url) =
        corral_test_support::browser::start_chromedriver(&driver).await;
    let client = corral_test_support::browser::connect(&chromium, &webdriver_url).await;

    // Drive first, close the browser always, then report: a failed check must not leave a
    // Chromium behind.
    let url = format!("http://{}/", gateway.addr);
    let shown = within(150, "driving the page", drive_page(&client, &url)).await;
    let _ = within(20, "closing the browser", client.close()).await;
    let _ = chromedriver.kill().await;
    let shown = shown.unwrap_or_else(|e| panic!("{e}"));
    eprintln!("the page showed key → frame latency {}", shown.key_latency);

    stack.wait_committed(1, 30).await;
    gateway.stop().await;
    within(30, "stack shutdown", stack.stop()).await;
    let records = episodes(dir.path());
    assert_eq!(records.len(), 1);
    let meta = &records[0].meta;
    assert_eq!(meta.operator_id, "alice");
    assert_eq!(meta.instruction, shown.instruction);
    assert_ne!(meta.outcome, EpisodeOutcome::Aborted);
    // The held arrows drove the pendulum: ~2.6 s of pushing at 20 Hz.
    let pushed = pushed_steps(&records[0]);
    assert!(pushed >= 20, "{pushed} steps pushed");
}
