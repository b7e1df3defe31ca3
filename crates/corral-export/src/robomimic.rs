//! `corral dataset export robomimic`: one robomimic HDF5 file per embodiment and task.
//!
//! Each file `<embodiment>-<task>.hdf5` holds, as robomimic's datasets do:
//!
//! * `data` with attributes `total` (frames) and `env_args` (JSON: `env_name` = task id,
//!   `type` = `"corral"`, `env_kwargs` with the embodiment, control rate and the first episode's
//!   simulator configuration);
//! * per episode `data/demo_<i>` (commit order, from 0) with attribute `num_samples` and
//!   corral's tags (`episode_id`, `operator_id`, `proficiency`, `instruction`, `success`,
//!   `seed`), and datasets `actions` (N, A), `rewards` (N), `dones` (N, 1 on the last frame),
//!   `states` (N, S: the flat robot state followed by the object poses) and `obs/`:
//!   `robot0_joint_pos`, `robot0_joint_vel`, `robot0_eef_pos`, `robot0_eef_quat` (when the
//!   robot has an end effector), `robot0_gripper_width`, `robot0_gripper_force` (with a
//!   gripper), `object` (object poses, when the task has objects) and `<camera>_image`
//!   (N, H, W, 3) `uint8` per RGB camera;
//! * `mask/<filter_key>`: demo names as fixed-length byte strings, per proficiency (`worse`,
//!   `okay`, `better` and the unions `worse_okay`, `okay_better`, `worse_better`, as robomimic's
//!   multi-human datasets have them) and per operator (`operator_<id>`); keys with no demo are
//!   not written.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use hdf5::types::{FixedAscii, VarLenUnicode};
use hdf5_metno as hdf5;
use ndarray::{ArrayView1, ArrayView2, ArrayView4};
use serde_json::json;

use crate::frames::{self, Frames, Layout, SourceOptions, camera_image};
use crate::{ExportError, ExportSummary};

/// Longest demo name a mask can hold, bytes.
pub const MASK_NAME_BYTES: usize = 32;

/// The proficiency classes and the unions robomimic's multi-human datasets define.
pub const PROFICIENCY_KEYS: [(&str, &[&str]); 6] = [
    ("worse", &["worse"]),
    ("okay", &["okay"]),
    ("better", &["better"]),
    ("worse_okay", &["worse", "okay"]),
    ("okay_better", &["okay", "better"]),
    ("worse_better", &["worse", "better"]),
];

/// Options of a robomimic export.
#[derive(Debug, Clone, Default)]
pub struct RobomimicOptions {
    /// Episode selection and action view.
    pub source: SourceOptions,
}

fn h5_err(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Hdf5 {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

/// A file-name-safe form of an embodiment or task name.
fn file_part(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Exports the selected episodes of `dataset` into `out_dir` (missing or empty), one HDF5 file
/// per embodiment and task. On failure the partly written output is removed.
pub fn export_robomimic(
    dataset: &Path,
    out_dir: &Path,
    options: &RobomimicOptions,
) -> Result<ExportSummary, ExportError> {
    let source = frames::select(dataset, &options.source, false)?;
    let existed = out_dir.exists();
    frames::prepare_output(out_dir)?;
    let result = write_all(&source, out_dir, options);
    if result.is_err() {
        if existed {
            if let Ok(entries) = fs::read_dir(out_dir) {
                for entry in entries.flatten() {
                    let _ = fs::remove_file(entry.path());
                }
            }
        } else {
            let _ = fs::remove_dir_all(out_dir);
        }
    }
    result
}

fn write_all(
    source: &frames::Source,
    out_dir: &Path,
    options: &RobomimicOptions,
) -> Result<ExportSummary, ExportError> {
    let mut summary = ExportSummary::default();
    for ((embodiment, task), episodes) in frames::by_embodiment_and_task(&source.episodes) {
        let path = out_dir.join(format!(
            "{}-{}.hdf5",
            file_part(&embodiment),
            file_part(&task)
        ));
        let frames = write_file(source, &path, &episodes, options)?;
        summary.files.push(path);
        summary.episodes += episodes.len() as u64;
        summary.frames += frames;
    }
    Ok(summary)
}

fn write_file(
    source: &frames::Source,
    path: &PathBuf,
    episodes: &[corral_wire::record::EpisodeMeta],
    options: &RobomimicOptions,
) -> Result<u64, ExportError> {
    let err = |e: hdf5::Error| h5_err(path, e);
    let file = hdf5::File::create(path).map_err(err)?;
    let data = file.create_group("data").map_err(err)?;
    let Some(first_meta) = episodes.first() else {
        return Ok(0);
    };
    let first = source.reader.read_episode(&first_meta.episode_id)?;
    let layout = Layout::of(&first, options.source.action)?;
    let env_kwargs = json!({
        "embodiment": first_meta.embodiment,
        "control_rate_hz": first_meta.control_rate_hz,
        "joint_names": first_meta.joint_names,
        "action_view": options.source.action.name(),
        "env_config": serde_json::from_str::<serde_json::Value>(&first_meta.env_config)
            .unwrap_or(serde_json::Value::Null),
    });
    let mut cached = Some(first);
    let mut total: u64 = 0;
    let mut masks: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (i, meta) in episodes.iter().enumerate() {
        let episode = match cached.take() {
            Some(e) => e,
            None => source.reader.read_episode(&meta.episode_id)?,
        };
        let frames = layout.frames(&episode)?;
        let name = format!("demo_{i}");
        if name.len() > MASK_NAME_BYTES {
            return Err(ExportError::Option(format!(
                "demo name {name} is longer than {MASK_NAME_BYTES} bytes"
            )));
        }
        let demo = data.create_group(&name).map_err(err)?;
        write_demo(&demo, &layout, &episode, &frames)
            .map_err(|reason| ExportError::episode(&meta.episode_id, reason))?;
        total += frames.len as u64;
        if !meta.proficiency.is_empty() {
            for (key, members) in PROFICIENCY_KEYS {
                if members.contains(&meta.proficiency.as_str()) {
                    masks.entry(key.to_owned()).or_default().push(name.clone());
                }
            }
        }
        masks
            .entry(format!("operator_{}", meta.operator_id))
            .or_default()
            .push(name);
    }
    write_scalar_attr(&data, "total", &total).map_err(err)?;
    let env_args = json!({
        "env_name": first_meta.task_id,
        "type": "corral",
        "env_kwargs": env_kwargs,
    });
    write_str_attr(&data, "env_args", &env_args.to_string()).map_err(err)?;
    let mask = file.create_group("mask").map_err(err)?;
    for (key, names) in &masks {
        let names: Vec<FixedAscii<MASK_NAME_BYTES>> = names
            .iter()
            .map(|n| FixedAscii::from_ascii(n.as_bytes()))
            .collect::<Result<_, _>>()
            .map_err(|e| h5_err(path, format!("mask {key}: {e}")))?;
        mask.new_dataset_builder()
            .with_data(&names[..])
            .create(key.as_str())
            .map_err(err)?;
    }
    file.close().map_err(err)?;
    Ok(total)
}

fn write_scalar_attr<T: hdf5::H5Type>(
    loc: &hdf5::Location,
    name: &str,
    value: &T,
) -> hdf5::Result<()> {
    loc.new_attr::<T>().create(name)?.write_scalar(value)
}

fn write_str_attr(loc: &hdf5::Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value
        .parse()
        .map_err(|e: hdf5::types::StringError| hdf5::Error::from(e.to_string().as_str()))?;
    write_scalar_attr(loc, name, &v)
}

fn dataset_2d(group: &hdf5::Group, name: &str, values: &[f64], n: usize) -> Result<(), String> {
    let width = values.len().checked_div(n).unwrap_or(0);
    let view = ArrayView2::from_shape((n, width), values).map_err(|e| e.to_string())?;
    group
        .new_dataset_builder()
        .with_data(view)
        .create(name)
        .map_err(|e| format!("{name}: {e}"))?;
    Ok(())
}

/// Columns `[from, from + width)` of a row-major array of `n` rows of `stride` values.
fn columns(values: &[f64], stride: usize, from: usize, width: usize) -> Vec<f64> {
    if stride == 0 {
        return Vec::new();
    }
    values
        .chunks_exact(stride)
        .flat_map(|row| row[from..from + width].iter().copied())
        .collect()
}

fn write_demo(
    demo: &hdf5::Group,
    layout: &Layout,
    episode: &corral_wire::worker_to_archiver::EpisodeRecord,
    frames: &Frames,
) -> Result<(), String> {
    let n = frames.len;
    write_scalar_attr(demo, "num_samples", &(n as u64)).map_err(|e| e.to_string())?;
    let meta = &episode.meta;
    for (key, value) in [
        ("episode_id", &meta.episode_id),
        ("operator_id", &meta.operator_id),
        ("proficiency", &meta.proficiency),
        ("instruction", &meta.instruction),
    ] {
        write_str_attr(demo, key, value).map_err(|e| e.to_string())?;
    }
    write_scalar_attr(demo, "success", &u8::from(meta.success)).map_err(|e| e.to_string())?;
    write_scalar_attr(demo, "seed", &meta.seed).map_err(|e| e.to_string())?;

    dataset_2d(demo, "actions", &frames.action, n)?;
    let h5 = |e: hdf5::Error| e.to_string();
    demo.new_dataset_builder()
        .with_data(ArrayView1::from(&frames.reward[..]))
        .create("rewards")
        .map_err(h5)?;
    let dones: Vec<u8> = (0..n).map(|i| u8::from(i + 1 == n)).collect();
    demo.new_dataset_builder()
        .with_data(ArrayView1::from(&dones[..]))
        .create("dones")
        .map_err(h5)?;
    let s = layout.state_names.len();
    let o = layout.object_names.len();
    let mut states = Vec::with_capacity(n * (s + o));
    for i in 0..n {
        states.extend_from_slice(&frames.state[i * s..(i + 1) * s]);
        states.extend_from_slice(&frames.objects[i * o..(i + 1) * o]);
    }
    dataset_2d(demo, "states", &states, n)?;

    let obs = demo.create_group("obs").map_err(h5)?;
    let j = layout.joint_names.len();
    dataset_2d(
        &obs,
        "robot0_joint_pos",
        &columns(&frames.state, s, 0, j),
        n,
    )?;
    dataset_2d(
        &obs,
        "robot0_joint_vel",
        &columns(&frames.state, s, j, j),
        n,
    )?;
    let mut at = 2 * j;
    if layout.has_ee {
        dataset_2d(&obs, "robot0_eef_pos", &columns(&frames.state, s, at, 3), n)?;
        dataset_2d(
            &obs,
            "robot0_eef_quat",
            &columns(&frames.state, s, at + 3, 4),
            n,
        )?;
        at += 7;
    }
    if layout.has_gripper {
        dataset_2d(
            &obs,
            "robot0_gripper_width",
            &columns(&frames.state, s, at, 1),
            n,
        )?;
        dataset_2d(
            &obs,
            "robot0_gripper_force",
            &columns(&frames.state, s, at + 1, 1),
            n,
        )?;
    }
    if o > 0 {
        dataset_2d(&obs, "object", &frames.objects, n)?;
    }
    for camera in &layout.cameras {
        let (h, w) = (camera.height as usize, camera.width as usize);
        let mut pixels = Vec::with_capacity(n * h * w * 3);
        for (i, step) in episode.steps.iter().enumerate() {
            let image = camera_image(&step.images, &camera.name)
                .ok_or_else(|| format!("step {i}: no frame from camera {}", camera.name))?;
            pixels.extend(frames::rgb8(image).map_err(|e| format!("step {i}: {e}"))?);
        }
        let view = ArrayView4::from_shape((n, h, w, 3), &pixels[..]).map_err(|e| e.to_string())?;
        obs.new_dataset_builder()
            .chunk((1, h, w, 3))
            .deflate(4)
            .with_data(view)
            .create(format!("{}_image", camera.name).as_str())
            .map_err(h5)?;
    }
    Ok(())
}
