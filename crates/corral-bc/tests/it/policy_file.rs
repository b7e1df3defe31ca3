//! The policy directory: a saved policy loads back identical, and every kind of damage is a
//! clear error naming the file and the problem.

use std::path::Path;

use corral_bc::policy::{META_FILE, WEIGHTS_FILE};
use corral_bc::{BcError, Policy, Selection, TrainOptions, train};
use corral_sim::scripted::OperatorProfile;

use crate::support;

/// A small policy trained on a few expert episodes, saved to `dir/policy.bc`.
fn saved_policy(dir: &Path) -> (Policy, std::path::PathBuf) {
    let dataset = dir.join("data");
    let config = support::reach();
    let episodes = support::scripted(&config, &OperatorProfile::expert(), "expert", 0, 3);
    support::write(&dataset, &episodes);
    let (policy, _) = train(
        &dataset,
        &Selection::default(),
        &TrainOptions {
            epochs: 2,
            hidden: vec![16],
            ..TrainOptions::default()
        },
        &mut |_| {},
    )
    .unwrap();
    let out = dir.join("policy.bc");
    policy.save(&out).unwrap();
    (policy, out)
}

#[test]
fn save_load_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let (policy, path) = saved_policy(dir.path());
    assert!(path.join(META_FILE).is_file() && path.join(WEIGHTS_FILE).is_file());
    let loaded = Policy::load(&path).unwrap();
    assert_eq!(loaded.meta(), policy.meta());
    let meta = loaded.meta();
    assert_eq!(meta.task_id, "reach");
    assert_eq!(meta.embodiment, "planar2");
    assert!(meta.env_config.options.randomization.enabled);
    assert_eq!(meta.features.objects, vec!["target".to_string()]);
    assert_eq!(meta.action.free, vec![0, 1]);
    // Same actions on the same observations.
    let mut env = corral_sim::build_env(&meta.env_config).unwrap();
    for seed in 0..5 {
        let observed = env.reset(seed);
        assert_eq!(
            loaded.act(&observed).unwrap(),
            policy.act(&observed).unwrap()
        );
    }
    // Saving over an existing policy replaces it.
    loaded.save(&path).unwrap();
    Policy::load(&path).unwrap();
}

fn load_err(path: &Path) -> String {
    let err = Policy::load(path).unwrap_err();
    assert!(
        matches!(err, BcError::BadPolicy { .. } | BcError::Io { .. }),
        "{err:?}"
    );
    err.to_string()
}

#[test]
fn bad_policy_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (_, good) = saved_policy(dir.path());
    let meta_text = std::fs::read_to_string(good.join(META_FILE)).unwrap();
    let weights = std::fs::read(good.join(WEIGHTS_FILE)).unwrap();
    let fresh = |name: &str| {
        let p = dir.path().join(name);
        std::fs::create_dir_all(&p).unwrap();
        std::fs::write(p.join(META_FILE), &meta_text).unwrap();
        std::fs::write(p.join(WEIGHTS_FILE), &weights).unwrap();
        p
    };

    let missing = dir.path().join("nope");
    let err = load_err(&missing);
    assert!(err.contains("nope"), "{err}");

    let file = dir.path().join("file.bc");
    std::fs::write(&file, b"x").unwrap();
    let err = load_err(&file);
    assert!(err.contains("is a file"), "{err}");

    let p = fresh("no-meta");
    std::fs::remove_file(p.join(META_FILE)).unwrap();
    let err = load_err(&p);
    assert!(err.contains("has no policy.json"), "{err}");

    let p = fresh("garbage-meta");
    std::fs::write(p.join(META_FILE), "{ not json").unwrap();
    let err = load_err(&p);
    assert!(
        err.contains("policy.json") && err.contains("metadata"),
        "{err}"
    );

    let p = fresh("future-version");
    std::fs::write(
        p.join(META_FILE),
        meta_text.replacen("\"version\": 1", "\"version\": 99", 1),
    )
    .unwrap();
    let err = load_err(&p);
    assert!(err.contains("format version 99"), "{err}");

    let p = fresh("wrong-inputs");
    let mut meta: serde_json::Value = serde_json::from_str(&meta_text).unwrap();
    meta["architecture"]["inputs"] = serde_json::json!(5);
    std::fs::write(p.join(META_FILE), meta.to_string()).unwrap();
    let err = load_err(&p);
    assert!(err.contains("5 inputs"), "{err}");

    let p = fresh("wider");
    let mut meta: serde_json::Value = serde_json::from_str(&meta_text).unwrap();
    meta["architecture"]["hidden"] = serde_json::json!([17]);
    std::fs::write(p.join(META_FILE), meta.to_string()).unwrap();
    let err = load_err(&p);
    assert!(
        err.contains("layers.0.weight") && err.contains("17"),
        "{err}"
    );

    let p = fresh("no-weights");
    std::fs::remove_file(p.join(WEIGHTS_FILE)).unwrap();
    let err = load_err(&p);
    assert!(err.contains("has no weights.safetensors"), "{err}");

    let p = fresh("torn-weights");
    std::fs::write(p.join(WEIGHTS_FILE), &weights[..weights.len() / 2]).unwrap();
    let err = load_err(&p);
    assert!(
        err.contains("weights.safetensors") && err.contains("safetensors"),
        "{err}"
    );
}
