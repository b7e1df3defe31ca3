//! A role failing inside the stack stops every other role at once, and its error is what the
//! stack returns.

use corral_stack::{Stack, StackError, StackOptions, plan_for, task_mix};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_worker_stops_the_stack_with_its_error() {
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_for(&task_mix(&[]).unwrap(), 2).unwrap();
    let mut options = StackOptions::new(dir.path().join("data"), plan);
    options.operators = vec![
        corral_coordinator::OperatorEntry::with_token("alice", "alice-token", "better").unwrap(),
    ];
    // An id the worker refuses as it starts.
    options.workers = vec!["w1".into(), "not a valid id!".into()];
    let mut stack = Stack::start(options).await.unwrap();
    let waited = tokio::time::timeout(std::time::Duration::from_secs(20), stack.failed()).await;
    assert!(waited.is_ok(), "the stack did not see the worker fail");
    let error = stack.workers_ready(2, 5).await.unwrap_err();
    assert!(
        matches!(&error, StackError::RoleFailed { role, .. } if role == "worker not a valid id!"),
        "{error:?}"
    );
    let error = tokio::time::timeout(std::time::Duration::from_secs(20), stack.stop())
        .await
        .unwrap()
        .unwrap_err();
    let source = std::error::Error::source(&error).unwrap().to_string();
    assert!(source.contains("must be 1-128 letters"), "{source}");
}
