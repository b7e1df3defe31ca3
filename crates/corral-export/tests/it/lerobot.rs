//! LeRobot v3.0: every file read back with the parquet crate and compared with the source.

use std::fs::File;
use std::path::Path;

use arrow_array::{
    Array, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, ListArray,
    RecordBatch, StringArray, StructArray,
};
use corral_export::{ActionView, LeRobotOptions, export_lerobot};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::fixtures;

fn read(path: &Path) -> (Vec<RecordBatch>, Vec<(String, String)>) {
    let builder = ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap()).unwrap();
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|kv| {
            kv.iter()
                .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default();
    let batches = builder.build().unwrap().map(|b| b.unwrap()).collect();
    (batches, kv)
}

fn col<'a, T: 'static>(b: &'a RecordBatch, name: &str) -> &'a T {
    b.column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<T>()
        .unwrap_or_else(|| {
            panic!(
                "column {name} has type {:?}",
                b.schema().field_with_name(name).unwrap().data_type()
            )
        })
}

fn i64s(batches: &[RecordBatch], name: &str) -> Vec<i64> {
    batches
        .iter()
        .flat_map(|b| col::<Int64Array>(b, name).values().to_vec())
        .collect()
}

fn f32_rows(batches: &[RecordBatch], name: &str) -> Vec<Vec<f32>> {
    let mut out = Vec::new();
    for b in batches {
        let list = col::<FixedSizeListArray>(b, name);
        for i in 0..list.len() {
            let v = list.value(i);
            out.push(
                v.as_any()
                    .downcast_ref::<Float32Array>()
                    .unwrap()
                    .values()
                    .to_vec(),
            );
        }
    }
    out
}

fn strings(batches: &[RecordBatch], name: &str) -> Vec<String> {
    batches
        .iter()
        .flat_map(|b| {
            let c = col::<StringArray>(b, name);
            (0..c.len())
                .map(|i| c.value(i).to_owned())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|x| *x as f32).collect()
}

#[test]
fn lerobot_round_trip_equals_the_source() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    let episodes = fixtures::single_embodiment();
    fixtures::write(&src, &episodes);
    let out = dir.path().join("out");
    let summary = export_lerobot(&src, &out, &LeRobotOptions::default()).unwrap();
    let total: usize = episodes.iter().map(|e| e.steps.len()).sum();
    assert_eq!(summary.episodes, 3);
    assert_eq!(summary.frames, total as u64);

    // info.json
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["robot_type"], "arm");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], total);
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["chunks_size"], 1000);
    assert!(info["video_path"].is_null());
    assert_eq!(info["splits"]["train"], "0:3");
    let features = &info["features"];
    // 2 positions, 2 velocities, 7 pose, 2 gripper.
    assert_eq!(
        features["observation.state"]["shape"],
        serde_json::json!([13])
    );
    assert_eq!(features["observation.state"]["names"][0], "shoulder.pos");
    assert_eq!(features["action"]["shape"], serde_json::json!([2]));
    assert_eq!(
        features["observation.environment_state"]["shape"],
        serde_json::json!([7])
    );
    assert_eq!(features["observation.images.front"]["dtype"], "image");
    assert_eq!(
        features["observation.images.front"]["shape"],
        serde_json::json!([fixtures::H, fixtures::W, 3])
    );
    assert_eq!(features["timestamp"]["dtype"], "float32");

    // Data.
    let (data, _) = read(&out.join("data/chunk-000/file-000.parquet"));
    let rows: usize = data.iter().map(|b| b.num_rows()).sum();
    assert_eq!(rows, total);
    // Every data column is a declared feature and vice versa (LeRobot casts to the features).
    let schema = data[0].schema();
    let mut columns: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let mut declared: Vec<&str> = features
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    columns.sort_unstable();
    declared.sort_unstable();
    assert_eq!(columns, declared);

    let state = f32_rows(&data, "observation.state");
    let action = f32_rows(&data, "action");
    let env = f32_rows(&data, "observation.environment_state");
    let episode_index = i64s(&data, "episode_index");
    let frame_index = i64s(&data, "frame_index");
    let index = i64s(&data, "index");
    let task_index = i64s(&data, "task_index");
    assert_eq!(index, (0..total as i64).collect::<Vec<_>>());
    let timestamps: Vec<f32> = data
        .iter()
        .flat_map(|b| col::<Float32Array>(b, "timestamp").values().to_vec())
        .collect();
    let dones: Vec<bool> = data
        .iter()
        .flat_map(|b| {
            let c = col::<BooleanArray>(b, "next.done");
            (0..c.len()).map(|i| c.value(i)).collect::<Vec<_>>()
        })
        .collect();
    let images: Vec<Vec<u8>> = data
        .iter()
        .flat_map(|b| {
            let s = col::<StructArray>(b, "observation.images.front");
            let bytes = s
                .column_by_name("bytes")
                .unwrap()
                .as_any()
                .downcast_ref::<BinaryArray>()
                .unwrap();
            (0..bytes.len())
                .map(|i| bytes.value(i).to_vec())
                .collect::<Vec<_>>()
        })
        .collect();

    let (tasks, kv) = read(&out.join("meta/tasks.parquet"));
    let task_strings = strings(&tasks, "__index_level_0__");
    assert_eq!(i64s(&tasks, "task_index"), vec![0, 1]);
    assert_eq!(
        task_strings,
        vec!["Do reach".to_owned(), "Do push".to_owned()]
    );
    let pandas = kv
        .iter()
        .find(|(k, _)| k == "pandas")
        .expect("pandas metadata");
    let pandas: serde_json::Value = serde_json::from_str(&pandas.1).unwrap();
    assert_eq!(
        pandas["index_columns"],
        serde_json::json!(["__index_level_0__"])
    );
    // pyarrow reads schema metadata from the embedded arrow schema: it must be there too.
    let file = File::open(out.join("meta/tasks.parquet")).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let embedded = builder
        .schema()
        .metadata()
        .get("pandas")
        .expect("pandas metadata in the arrow schema");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(embedded).unwrap(),
        pandas
    );

    let mut row = 0;
    for (e, episode) in episodes.iter().enumerate() {
        for (i, step) in episode.steps.iter().enumerate() {
            assert_eq!(episode_index[row], e as i64);
            assert_eq!(frame_index[row], i as i64);
            assert_eq!(timestamps[row], (i as f64 / 10.0) as f32);
            assert_eq!(dones[row], i + 1 == episode.steps.len());
            let mut expected = step.state.joint_positions.clone();
            expected.extend(&step.state.joint_velocities);
            let pose = step.state.ee_pose.unwrap();
            expected.extend(pose.position);
            expected.extend(pose.orientation);
            let g = step.gripper.unwrap();
            expected.extend([g.width_m, g.force_n]);
            assert_eq!(
                state[row],
                f32s(&expected),
                "state of {} step {i}",
                episode.meta.episode_id
            );
            let commanded = match &step.action_commanded {
                Some(corral_wire::teleop_to_worker::ActionPayload::JointPositions(v)) => v.clone(),
                // Before the first command the worker held the joints where they were.
                None => step.state.joint_positions.clone(),
                other => panic!("unexpected {other:?}"),
            };
            assert_eq!(action[row], f32s(&commanded));
            let o = &step.objects[0].pose;
            let mut obj = o.position.to_vec();
            obj.extend(o.orientation);
            assert_eq!(env[row], f32s(&obj));
            assert_eq!(
                images[row], step.images[0].data,
                "PNG bytes are stored as they are"
            );
            assert_eq!(
                task_strings[task_index[row] as usize],
                episode.meta.instruction
            );
            row += 1;
        }
    }

    // Episodes metadata.
    let (eps, _) = read(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    assert_eq!(i64s(&eps, "episode_index"), vec![0, 1, 2]);
    assert_eq!(i64s(&eps, "length"), vec![5, 7, 4]);
    assert_eq!(i64s(&eps, "dataset_from_index"), vec![0, 5, 12]);
    assert_eq!(i64s(&eps, "dataset_to_index"), vec![5, 12, 16]);
    assert_eq!(i64s(&eps, "data/chunk_index"), vec![0, 0, 0]);
    assert_eq!(i64s(&eps, "data/file_index"), vec![0, 0, 0]);
    assert_eq!(i64s(&eps, "meta/episodes/chunk_index"), vec![0, 0, 0]);
    assert_eq!(strings(&eps, "operator_id"), vec!["alice", "bob", "bob"]);
    assert_eq!(
        strings(&eps, "proficiency"),
        vec!["better", "worse", "worse"]
    );
    assert_eq!(
        strings(&eps, "corral_episode_id"),
        vec!["s1-e000", "s1-e001", "s1-e002"]
    );
    let tasks_col = col::<ListArray>(&eps[0], "tasks");
    let t1 = tasks_col.value(1);
    assert_eq!(
        t1.as_any().downcast_ref::<StringArray>().unwrap().value(0),
        "Do push"
    );
    // Per-episode statistics of the state's first dimension in episode 1.
    let mean = col::<ListArray>(&eps[0], "stats/observation.state/mean").value(1);
    let mean0 = mean
        .as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap()
        .value(0);
    let src: Vec<f64> = episodes[1]
        .steps
        .iter()
        .map(|s| s.state.joint_positions[0])
        .collect();
    let expected_mean = src.iter().sum::<f64>() / src.len() as f64;
    assert!(
        (mean0 - expected_mean).abs() < 1e-12,
        "{mean0} vs {expected_mean}"
    );

    // stats.json over the whole export.
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    let all: Vec<f64> = episodes
        .iter()
        .flat_map(|e| e.steps.iter().map(|s| s.state.joint_positions[0]))
        .collect();
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let std = (all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let s = &stats["observation.state"];
    assert_eq!(s["count"], serde_json::json!([total]));
    assert!((s["mean"][0].as_f64().unwrap() - mean).abs() < 1e-12);
    assert!((s["std"][0].as_f64().unwrap() - std).abs() < 1e-12);
    let min = all.iter().copied().fold(f64::INFINITY, f64::min);
    let max = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(s["min"][0].as_f64().unwrap(), min);
    assert_eq!(s["max"][0].as_f64().unwrap(), max);
    let mut sorted = all.clone();
    sorted.sort_by(f64::total_cmp);
    let q = s["q50"][0].as_f64().unwrap();
    assert!(q >= sorted[0] && q <= sorted[sorted.len() - 1]);
    for key in ["q01", "q10", "q90", "q99"] {
        assert!(s[key].is_array(), "{key}");
    }
    assert_eq!(
        stats["observation.images.front"]["mean"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    assert!(stats["action"]["mean"].is_array());
}

#[test]
fn standardized_action_view_and_fps_override() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    let episodes = fixtures::single_embodiment();
    fixtures::write(&src, &episodes);
    let out = dir.path().join("out");
    let mut options = LeRobotOptions::default();
    options.source.action = ActionView::Standard;
    options.fps = Some(20.0);
    export_lerobot(&src, &out, &options).unwrap();
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["fps"], 20);
    assert_eq!(info["features"]["action"]["shape"], serde_json::json!([7]));
    let (data, _) = read(&out.join("data/chunk-000/file-000.parquet"));
    let action = f32_rows(&data, "action");
    let steps = &episodes[0].steps;
    let expected = corral_dataset::standard_action(steps, 1).values;
    assert_eq!(action[1], f32s(&expected));
    let ts = col::<Float32Array>(&data[0], "timestamp").value(3);
    assert_eq!(ts, (3.0f64 / 20.0) as f32);
}
