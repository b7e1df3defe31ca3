//! A coordinator that (re)appears learns which sessions the worker still hosts: each hello
//! lists them. Without that, a coordinator that lost sight of the worker (a restart, a link that
//! dropped) would count the worker's slots as free while the worker refuses new sessions.

use corral_bus::{Bus, BusConfig, keys};
use corral_wire::Message;

use crate::actions::{open_on_w1, within};

/// Stands in for a coordinator: declares its presence, answers the next hello (Ack), returns it.
async fn next_hello(bus: &Bus) -> corral_wire::worker_to_coordinator::WorkerHello {
    let _alive = bus.alive(keys::ALIVE_COORDINATOR).await.unwrap();
    let hellos = bus.queryable(keys::COORDINATOR_WORKERS, 8).await.unwrap();
    let request = within(20, "a hello", hellos.recv()).await.unwrap();
    let Message::WorkerHello(hello) = request.message.clone() else {
        panic!("not a hello: {}", request.message.kind());
    };
    request.reply(&Message::Ack).await.unwrap();
    hello
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_hello_lists_the_sessions_hosted_then() {
    let endpoint = corral_bus::free_tcp_endpoint().unwrap();
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .unwrap();
    let client = BusConfig::client(vec![endpoint]);
    let stop = tokio_util::sync::CancellationToken::new();
    let worker = tokio::spawn(corral_worker::run(
        crate::actions::worker_config(&client),
        stop.clone().cancelled_owned(),
    ));

    // First coordinator: the worker hosts nothing yet.
    let first = Bus::open(&client).await.unwrap();
    let hello = next_hello(&first).await;
    assert_eq!(hello.worker_id, "w1");
    assert!(hello.active_sessions.is_empty(), "{hello:?}");
    open_on_w1(&first).await;
    // The coordinator goes away (its token with it) and another appears.
    first.close().await;
    let second = Bus::open(&client).await.unwrap();
    let hello = next_hello(&second).await;
    assert_eq!(hello.active_sessions, vec![crate::actions::SID.to_string()]);

    second.close().await;
    stop.cancel();
    within(30, "worker shutdown", worker)
        .await
        .unwrap()
        .unwrap();
    router.close().await;
}
