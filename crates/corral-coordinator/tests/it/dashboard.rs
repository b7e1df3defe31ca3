//! The web dashboard, served from a hand-built [`Status`] in a watch channel: `/status.json`
//! over plain HTTP, and the page itself in headless Chromium through WebDriver, including that
//! it follows a change of the status and shows config strings as text, never as markup.
//!
//! The browser test needs the Debian packages `chromium` and `chromium-driver`. Without them it
//! prints why and passes, unless `CORRAL_REQUIRE_BROWSER=1` (set by `.ci/run`) makes it fail.

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use corral_wire::coordinator_to_client::{OperatorStatus, PlanRowStatus, Status, WorkerStatus};
use fantoccini::{Client, Locator};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;

/// A timeout on every await, so a hung browser or server fails the test with a reason.
/// (Local rather than `corral_test_support::within`: that crate depends on this one, and the
/// dashboard tests need nothing else from it.)
async fn within<F: Future>(secs: u64, what: &str, fut: F) -> F::Output {
    match tokio::time::timeout(Duration::from_secs(secs), fut).await {
        Ok(v) => v,
        Err(_) => panic!("timed out after {secs} s: {what}"),
    }
}

fn status() -> Status {
    Status {
        at_ns: 1_700_000_000_000_000_000,
        operators: vec![
            OperatorStatus {
                operator_id: "alice".into(),
                proficiency: "better".into(),
                state: "in_session".into(),
                session_id: Some("s-0001".into()),
                session_left_s: Some(1500.0),
                break_left_s: None,
                today_s: 3725.0,
                committed: 12,
            },
            OperatorStatus {
                operator_id: "bob".into(),
                // Labels come from config files: the page must show them, not run them.
                proficiency: "<i>okay</i><script>document.title='owned'</script>".into(),
                state: "on_break".into(),
                session_id: None,
                session_left_s: None,
                break_left_s: Some(60.0),
                today_s: 1800.0,
                committed: 3,
            },
        ],
        plan: vec![
            PlanRowStatus {
                task_id: "pendulum-swingup".into(),
                embodiment: "pendulum".into(),
                target: 10,
                successes: 3,
                committed: 4,
                operators: 2,
                min_operators: 3,
                top_share: 0.5,
            },
            PlanRowStatus {
                task_id: "reach".into(),
                embodiment: "arm2".into(),
                target: 4,
                successes: 0,
                committed: 0,
                operators: 0,
                min_operators: 2,
                top_share: 0.0,
            },
        ],
        workers: vec![WorkerStatus {
            worker_id: "w1".into(),
            capacity: 4,
            sessions: 1,
        }],
        plan_complete: false,
    }
}

/// A dashboard on 127.0.0.1:0 serving `rx`; send on the returned sender to stop it.
struct Served {
    addr: SocketAddr,
    stop: oneshot::Sender<()>,
    task: JoinHandle<std::io::Result<()>>,
}

async fn serve(rx: watch::Receiver<Status>) -> Served {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(corral_coordinator::serve_dashboard(listener, rx, async {
        let _ = stopped.await;
    }));
    Served { addr, stop, task }
}

impl Served {
    async fn stop(self) {
        let _ = self.stop.send(());
        within(10, "dashboard shutdown", self.task)
            .await
            .unwrap()
            .unwrap();
    }
}

/// One HTTP/1.1 GET on a fresh connection: (status code, head, body).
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

#[tokio::test]
async fn status_json_is_the_latest_status_and_the_page_is_self_contained() {
    let (tx, rx) = watch::channel(status());
    let served = serve(rx).await;

    let (code, head, body) = within(10, "GET /status.json", get(served.addr, "/status.json")).await;
    assert_eq!(code, 200, "{head}");
    assert!(head.contains("content-type: application/json"), "{head}");
    assert!(head.contains("cache-control: no-store"), "{head}");
    let got: Status = serde_json::from_str(&body).unwrap();
    assert_eq!(got, status());

    tx.send_modify(|s| s.plan[0].successes = 4);
    let (_, _, body) = within(
        10,
        "GET /status.json again",
        get(served.addr, "/status.json"),
    )
    .await;
    let got: Status = serde_json::from_str(&body).unwrap();
    assert_eq!(got.plan[0].successes, 4);

    let (code, head, page) = within(10, "GET /", get(served.addr, "/")).await;
    assert_eq!(code, 200, "{head}");
    assert!(head.contains("content-type: text/html"), "{head}");
    assert!(head.contains("content-security-policy:"), "{head}");
    assert!(page.contains("status.json"), "the page must load its data");
    // Nothing from elsewhere: no external scripts, styles or fonts.
    assert!(!page.contains("http://") && !page.contains("https://"));

    let (code, _, _) = within(10, "GET /nope", get(served.addr, "/nope")).await;
    assert_eq!(code, 404);
    served.stop().await;
}

#[tokio::test]
async fn headless_chromium_shows_operators_plan_and_workers_and_follows_changes() {
    let (chromium, driver) = match corral_test_support::browser::find() {
        Ok(found) => found,
        Err(why) => {
            if std::env::var("CORRAL_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
                panic!("CORRAL_REQUIRE_BROWSER=1 but the browser test cannot run: {why}");
            }
            eprintln!("skipping the headless Chromium dashboard test: {why}");
            return;
        }
    };
    let (tx, rx) = watch::channel(status());
    let served = serve(rx).await;
    let (mut chromedriver, webdriver_url) =
        corral_test_support::browser::start_chromedriver(&driver).await;

    let client = corral_test_support::browser::connect(&chromium, &webdriver_url).await;

    // Check first, close the browser always, then report: a failed check must not leave a
    // Chromium behind.
    let outcome = within(
        60,
        "the dashboard checks",
        check_page(&client, served.addr, &tx),
    )
    .await;
    served.stop().await;
    // The coordinator goes away: the page keeps the last status and says it is stale.
    let outcome = match outcome {
        Ok(()) => {
            within(
                30,
                "the page to notice",
                wait_for(
                    &client,
                    "//p[@id='meta' and @class='stale']",
                    "that the coordinator stopped answering",
                ),
            )
            .await
        }
        failed => failed,
    };
    let kept = cells(&client, "#workers tr[data-worker='w2']").await;
    let _ = within(20, "closing the browser", client.close()).await;
    let _ = chromedriver.kill().await;
    if let Err(e) = outcome.and(kept.map(|_| ())) {
        panic!("{e}");
    }
}

type Checked = Result<(), String>;

fn ensure(ok: bool, what: impl FnOnce() -> String) -> Checked {
    if ok { Ok(()) } else { Err(what()) }
}

/// Texts of the cells of the first row matching `row`. The page rebuilds its tables on every
/// refresh, so a row found just before a refresh goes stale while its cells are read: then it
/// is found again (a few times, 100 ms apart).
async fn cells(client: &Client, row: &str) -> Result<Vec<String>, String> {
    let mut attempt = 0;
    loop {
        match cells_once(client, row).await {
            Err(e) if e.contains("stale element") && attempt < 20 => {
                attempt += 1;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            result => return result,
        }
    }
}

async fn cells_once(client: &Client, row: &str) -> Result<Vec<String>, String> {
    let tr = client
        .find(Locator::Css(row))
        .await
        .map_err(|e| format!("no row {row}: {e}"))?;
    let mut texts = Vec::new();
    for td in tr
        .find_all(Locator::Css("td"))
        .await
        .map_err(|e| e.to_string())?
    {
        texts.push(td.text().await.map_err(|e| e.to_string())?);
    }
    Ok(texts)
}

/// Waits until an element matching the XPath `xpath` is on the page.
async fn wait_for(client: &Client, xpath: &str, what: &str) -> Checked {
    client
        .wait()
        .at_most(Duration::from_secs(15))
        .every(Duration::from_millis(100))
        .for_element(Locator::XPath(xpath))
        .await
        .map(|_| ())
        .map_err(|e| format!("the page never showed {what} ({xpath}): {e}"))
}

async fn check_page(client: &Client, addr: SocketAddr, tx: &watch::Sender<Status>) -> Checked {
    client
        .goto(&format!("http://{addr}/"))
        .await
        .map_err(|e| format!("loading the page: {e}"))?;
    wait_for(
        client,
        "//table[@id='operators']//td[text()='alice']",
        "the operators table",
    )
    .await?;

    let alice = cells(client, "#operators tr[data-operator='alice']").await?;
    ensure(
        alice
            == [
                "alice",
                "better",
                "in_session",
                "s-0001",
                "25:00",
                "–",
                "1:02:05",
                "12",
            ],
        || format!("alice's row: {alice:?}"),
    )?;
    let bob = cells(client, "#operators tr[data-operator='bob']").await?;
    ensure(
        bob.get(1).map(String::as_str)
            == Some("<i>okay</i><script>document.title='owned'</script>"),
        || format!("bob's proficiency must show as text: {bob:?}"),
    )?;
    ensure(bob.get(5).map(String::as_str) == Some("1:00"), || {
        format!("bob's break: {bob:?}")
    })?;
    let injected = client
        .find_all(Locator::Css("#operators i, #operators script"))
        .await
        .map_err(|e| e.to_string())?;
    ensure(injected.is_empty(), || {
        "a config label became markup".to_string()
    })?;
    let title = client.title().await.map_err(|e| e.to_string())?;
    ensure(title == "corral status", || format!("title: {title}"))?;

    let row = cells(client, "#plan tr[data-task='pendulum-swingup']").await?;
    ensure(
        row == [
            "pendulum-swingup",
            "pendulum",
            "3 / 10",
            "4",
            "2 / 3",
            "50%",
        ],
        || format!("plan row: {row:?}"),
    )?;
    let fill = client
        .find(Locator::Css(
            "#plan tr[data-task='pendulum-swingup'] .bar .fill",
        ))
        .await
        .map_err(|e| format!("no progress bar: {e}"))?;
    let style = fill.attr("style").await.map_err(|e| e.to_string())?;
    ensure(style.as_deref() == Some("width: 30%;"), || {
        format!("progress bar of 3 / 10: style {style:?}")
    })?;
    let reach = cells(client, "#plan tr[data-task='reach']").await?;
    ensure(reach.get(2).map(String::as_str) == Some("0 / 4"), || {
        format!("second plan row: {reach:?}")
    })?;

    let worker = cells(client, "#workers tr[data-worker='w1']").await?;
    ensure(worker == ["w1", "1 / 4"], || {
        format!("worker row: {worker:?}")
    })?;
    let meta = client
        .find(Locator::Id("meta"))
        .await
        .map_err(|e| e.to_string())?
        .text()
        .await
        .map_err(|e| e.to_string())?;
    ensure(meta.contains("plan in progress"), || {
        format!("meta: {meta}")
    })?;

    // The coordinator moves on: the page follows without a reload.
    tx.send_modify(|s| {
        s.plan[0].successes = 10;
        s.plan[0].committed = 11;
        s.operators[0].state = "on_break".into();
        s.operators[0].session_id = None;
        s.operators[0].session_left_s = None;
        s.operators[0].break_left_s = Some(600.0);
        s.workers.push(WorkerStatus {
            worker_id: "w2".into(),
            capacity: 2,
            sessions: 2,
        });
    });
    wait_for(
        client,
        "//table[@id='plan']//tr[@data-task='pendulum-swingup']//span[text()='10 / 10']",
        "the plan row's new progress",
    )
    .await?;
    wait_for(
        client,
        "//table[@id='workers']//tr[@data-worker='w2']",
        "the new worker",
    )
    .await?;
    let alice = cells(client, "#operators tr[data-operator='alice']").await?;
    ensure(
        alice
            == [
                "alice", "better", "on_break", "–", "–", "10:00", "1:02:05", "12",
            ],
        || format!("alice's row after the change: {alice:?}"),
    )?;
    let bar = client
        .find(Locator::Css("#plan tr[data-task='pendulum-swingup'] .bar"))
        .await
        .map_err(|e| e.to_string())?;
    let class = bar.attr("class").await.map_err(|e| e.to_string())?;
    ensure(class.as_deref() == Some("bar met"), || {
        format!("a met plan line's bar: class {class:?}")
    })?;
    let w2 = cells(client, "#workers tr[data-worker='w2']").await?;
    ensure(w2 == ["w2", "2 / 2"], || format!("new worker row: {w2:?}"))?;
    let class = client
        .find(Locator::Css("#workers tr[data-worker='w2'] .bar"))
        .await
        .map_err(|e| e.to_string())?
        .attr("class")
        .await
        .map_err(|e| e.to_string())?;
    ensure(class.as_deref() == Some("bar full"), || {
        format!("a full worker's bar: class {class:?}")
    })?;
    Ok(())
}
