//! `corral dataset validate --replay`: a fresh collection re-simulates bit for bit; a recorded
//! state changed at one step is reported as a divergence at that step and field (exit non-zero,
//! in JSON and in text); an env_config that does not parse makes its episode not replayable,
//! with the reason, never a panic.

use corral_dataset::CommitTags;
use corral_dataset::verdicts::GATE_VERSION;

use crate::{collect, corral, json, rewrite, text};

#[test]
fn a_fresh_dataset_replays_identical_and_a_changed_state_diverges_where_it_was_changed() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    collect(&data);

    let out = corral(&["dataset", "validate", "--replay", "--json"], &data);
    assert!(out.status.success(), "{}", text(&out));
    let report = json(&out);
    let replay = &report["replay"];
    assert_eq!(replay["episodes"], 4, "{replay:#}");
    assert_eq!(replay["identical"], 4, "{replay:#}");
    assert_eq!(replay["diverged"], serde_json::json!([]), "{replay:#}");
    assert_eq!(
        replay["not_replayable"],
        serde_json::json!([]),
        "{replay:#}"
    );
    // One job re-simulates the same way.
    let out = corral(
        &["dataset", "validate", "--replay", "--jobs", "1", "--json"],
        &data,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(json(&out)["replay"]["identical"], 4);
    // Without --replay there is no replay section.
    let out = corral(&["dataset", "validate", "--json"], &data);
    assert!(out.status.success(), "{}", text(&out));
    assert!(json(&out).get("replay").is_none());

    // The second episode: one joint position moved at step 7. The third: an env_config that
    // does not parse.
    let changed = tmp.path().join("changed");
    let k = 7;
    let mut ids = Vec::new();
    let mut original = 0.0;
    let mut moved = 0.0;
    rewrite(&data, &changed, |i, record| {
        ids.push(record.meta.episode_id.clone());
        if i == 1 {
            let q = &mut record.steps[k].state.joint_positions[0];
            original = *q;
            *q += 0.001;
            moved = *q;
        }
        if i == 2 {
            record.meta.env_config = "{ not json".into();
        }
        CommitTags {
            gate_version: Some(GATE_VERSION),
            ..CommitTags::default()
        }
    });

    let out = corral(&["dataset", "validate", "--replay", "--json"], &changed);
    assert!(
        !out.status.success(),
        "a divergence must fail validate: {}",
        text(&out)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("1 of 4 episodes diverge from their re-simulation")
            && stderr.contains("1 of 4 episodes cannot be re-simulated"),
        "{stderr}"
    );
    let report = json(&out);
    let replay = &report["replay"];
    assert_eq!(replay["episodes"], 4, "{replay:#}");
    assert_eq!(replay["identical"], 2, "{replay:#}");
    assert_eq!(
        replay["diverged"],
        serde_json::json!([{
            "episode_id": ids[1],
            "field": "state.joint_positions[0]",
            "step": k,
            "recorded": moved,
            "replayed": original,
        }]),
        "{replay:#}"
    );
    let not = replay["not_replayable"].as_array().unwrap();
    assert_eq!(not.len(), 1, "{replay:#}");
    assert_eq!(not[0]["episode_id"], ids[2].as_str());
    let reason = not[0]["reason"].as_str().unwrap();
    assert!(reason.contains("env_config"), "{reason}");

    // The text form names them too.
    let out = corral(&["dataset", "validate", "--replay"], &changed);
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!(
            "{}  REPLAY DIVERGED at step {k}: state.joint_positions[0] recorded {moved}, \
             replayed {original}",
            ids[1]
        )),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("{}  NOT REPLAYABLE: ", ids[2])),
        "{stdout}"
    );
    assert!(
        stdout.contains("2 identical, 1 diverged, 1 not replayable"),
        "{stdout}"
    );
}
