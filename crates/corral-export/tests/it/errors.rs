//! Bad input fails with an error naming the problem, and writes nothing.

use corral_export::{
    ExportError, LeRobotOptions, RobomimicOptions, export_lerobot, export_robomimic,
};

use crate::fixtures;

#[test]
fn empty_dataset_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    fixtures::write(&src, &[]);
    let out = dir.path().join("out");
    let err = export_lerobot(&src, &out, &LeRobotOptions::default()).unwrap_err();
    assert!(matches!(err, ExportError::Empty { .. }), "{err}");
    assert!(err.to_string().contains("no episodes"), "{err}");
    let err = export_robomimic(&src, &out, &RobomimicOptions::default()).unwrap_err();
    assert!(matches!(err, ExportError::Empty { .. }), "{err}");
    assert!(!out.exists());
}

#[test]
fn mixed_embodiments_need_a_choice_and_unknown_ones_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    fixtures::write(&src, &fixtures::mixed());
    let out = dir.path().join("out");
    let err = export_lerobot(&src, &out, &LeRobotOptions::default()).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("arm, crane") && text.contains("--embodiment"),
        "{text}"
    );
    assert!(!out.exists());

    let mut options = LeRobotOptions::default();
    options.source.embodiment = Some("gantry".into());
    let err = export_lerobot(&src, &out, &options).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("\"gantry\"") && text.contains("arm, crane"),
        "{text}"
    );

    options.source.embodiment = Some("crane".into());
    let summary = export_lerobot(&src, &out, &options).unwrap();
    assert_eq!((summary.episodes, summary.frames), (1, 3));
}

#[test]
fn non_empty_output_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    fixtures::write(&src, &fixtures::single_embodiment());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let err = export_lerobot(&src, &out, &LeRobotOptions::default()).unwrap_err();
    assert!(matches!(err, ExportError::OutputNotEmpty { .. }), "{err}");
    assert!(err.to_string().contains("not empty"), "{err}");
    let err = export_robomimic(&src, &out, &RobomimicOptions::default()).unwrap_err();
    assert!(matches!(err, ExportError::OutputNotEmpty { .. }), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);

    // An empty directory is fine.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    export_robomimic(&src, &empty, &RobomimicOptions::default()).unwrap();
}

#[test]
fn bad_fps_is_refused_and_the_output_removed() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    fixtures::write(&src, &fixtures::single_embodiment());
    let out = dir.path().join("out");
    let options = LeRobotOptions {
        fps: Some(0.0),
        ..LeRobotOptions::default()
    };
    let err = export_lerobot(&src, &out, &options).unwrap_err();
    assert!(err.to_string().contains("--fps"), "{err}");
    assert!(!out.exists());
}
