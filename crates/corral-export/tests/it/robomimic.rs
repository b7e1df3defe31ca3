//! robomimic: every file read back with libhdf5 and compared with the source.

use corral_export::{RobomimicOptions, export_robomimic};
use hdf5::types::{FixedAscii, VarLenUnicode};
use hdf5_metno as hdf5;

use crate::fixtures;

fn mask(file: &hdf5::File, key: &str) -> Vec<String> {
    file.dataset(&format!("mask/{key}"))
        .unwrap()
        .read_raw::<FixedAscii<32>>()
        .unwrap()
        .iter()
        .map(|s| s.as_str().to_owned())
        .collect()
}

#[test]
fn robomimic_round_trip_equals_the_source() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    let episodes = fixtures::mixed();
    fixtures::write(&src, &episodes);
    let out = dir.path().join("out");
    let summary = export_robomimic(&src, &out, &RobomimicOptions::default()).unwrap();
    assert_eq!(summary.episodes, 4);
    let mut names: Vec<String> = summary
        .files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["arm-push.hdf5", "arm-reach.hdf5", "crane-reach.hdf5"]
    );

    let file = hdf5::File::open(out.join("arm-reach.hdf5")).unwrap();
    let data = file.group("data").unwrap();
    // arm/reach: s1-e000 (alice, better, 5 steps) and s1-e002 (bob, worse, 4 steps).
    let reach = [&episodes[0], &episodes[2]];
    assert_eq!(data.attr("total").unwrap().read_scalar::<u64>().unwrap(), 9);
    let env_args = data
        .attr("env_args")
        .unwrap()
        .read_scalar::<VarLenUnicode>()
        .unwrap();
    let env_args: serde_json::Value = serde_json::from_str(env_args.as_str()).unwrap();
    assert_eq!(env_args["env_name"], "reach");
    assert_eq!(env_args["env_kwargs"]["embodiment"], "arm");
    assert_eq!(env_args["env_kwargs"]["env_config"]["task"], "x");
    let mut demos = data.member_names().unwrap();
    demos.sort();
    assert_eq!(demos, ["demo_0", "demo_1"]);
    for (d, episode) in reach.iter().enumerate() {
        let demo = data.group(&format!("demo_{d}")).unwrap();
        let n = episode.steps.len();
        assert_eq!(
            demo.attr("num_samples")
                .unwrap()
                .read_scalar::<u64>()
                .unwrap(),
            n as u64
        );
        let id = demo
            .attr("episode_id")
            .unwrap()
            .read_scalar::<VarLenUnicode>()
            .unwrap();
        assert_eq!(id.as_str(), episode.meta.episode_id);
        let op = demo
            .attr("operator_id")
            .unwrap()
            .read_scalar::<VarLenUnicode>()
            .unwrap();
        assert_eq!(op.as_str(), episode.meta.operator_id);
        let actions = demo.dataset("actions").unwrap().read_2d::<f64>().unwrap();
        assert_eq!(actions.shape(), [n, 2]);
        let joint_pos = demo
            .dataset("obs/robot0_joint_pos")
            .unwrap()
            .read_2d::<f64>()
            .unwrap();
        let eef = demo
            .dataset("obs/robot0_eef_pos")
            .unwrap()
            .read_2d::<f64>()
            .unwrap();
        let object = demo
            .dataset("obs/object")
            .unwrap()
            .read_2d::<f64>()
            .unwrap();
        let width = demo
            .dataset("obs/robot0_gripper_width")
            .unwrap()
            .read_2d::<f64>()
            .unwrap();
        let rewards = demo.dataset("rewards").unwrap().read_1d::<f64>().unwrap();
        let dones = demo.dataset("dones").unwrap().read_1d::<u8>().unwrap();
        let states = demo.dataset("states").unwrap().read_2d::<f64>().unwrap();
        assert_eq!(states.shape(), [n, 13 + 7]);
        let image = demo
            .dataset("obs/front_image")
            .unwrap()
            .read_dyn::<u8>()
            .unwrap();
        assert_eq!(
            image.shape(),
            [n, fixtures::H as usize, fixtures::W as usize, 3]
        );
        for (i, step) in episode.steps.iter().enumerate() {
            assert_eq!(joint_pos.row(i).to_vec(), step.state.joint_positions);
            assert_eq!(
                eef.row(i).to_vec(),
                step.state.ee_pose.unwrap().position.to_vec()
            );
            assert_eq!(width[[i, 0]], step.gripper.unwrap().width_m);
            assert_eq!(object[[i, 0]], step.objects[0].pose.position[0]);
            assert_eq!(states[[i, 0]], step.state.joint_positions[0]);
            assert_eq!(rewards[i], step.reward);
            assert_eq!(dones[i], u8::from(i + 1 == n));
            let expected = match &step.action_commanded {
                Some(corral_wire::teleop_to_worker::ActionPayload::JointPositions(v)) => v.clone(),
                None => step.state.joint_positions.clone(),
                other => panic!("unexpected {other:?}"),
            };
            assert_eq!(actions.row(i).to_vec(), expected);
        }
        // A frame's pixels equal the decoded PNG.
        let seed = episode.meta.seed as u32;
        let raw = fixtures::png(2 + seed).1;
        let got: Vec<u8> = image
            .index_axis(ndarray::Axis(0), 2)
            .iter()
            .copied()
            .collect();
        assert_eq!(got, raw);
    }
    assert_eq!(mask(&file, "better"), ["demo_0"]);
    assert_eq!(mask(&file, "worse"), ["demo_1"]);
    assert_eq!(mask(&file, "worse_better"), ["demo_0", "demo_1"]);
    assert_eq!(mask(&file, "okay_better"), ["demo_0"]);
    assert_eq!(mask(&file, "operator_alice"), ["demo_0"]);
    assert_eq!(mask(&file, "operator_bob"), ["demo_1"]);
    assert!(
        file.dataset("mask/okay").is_err(),
        "no okay demo, no okay key"
    );

    let crane = hdf5::File::open(out.join("crane-reach.hdf5")).unwrap();
    assert_eq!(mask(&crane, "okay"), ["demo_0"]);
    assert_eq!(mask(&crane, "okay_better"), ["demo_0"]);
    assert_eq!(mask(&crane, "worse_okay"), ["demo_0"]);
    assert_eq!(mask(&crane, "operator_carol"), ["demo_0"]);
}
