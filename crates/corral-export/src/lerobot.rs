//! `corral dataset export lerobot`: one LeRobot v3.0 dataset per embodiment.
//!
//! Layout written (paths relative to the output directory):
//!
//! * `data/chunk-000/file-000.parquet` — one row per frame: `observation.state`,
//!   `observation.environment_state` (object poses, when the task has objects), `action`,
//!   `next.reward`, `next.done`, `next.success`, one `observation.images.<camera>` image
//!   (struct `{bytes, path}`, PNG bytes) per RGB camera, and LeRobot's `timestamp`
//!   (`frame_index / fps`), `frame_index`, `episode_index`, `index`, `task_index`.
//! * `meta/info.json` — `codebase_version` `v3.0`, `robot_type`, `fps`, `features`, totals,
//!   `chunks_size`, `data_path`, `video_path` (null: frames are stored as images), `splits`.
//! * `meta/stats.json` — per feature `min`, `max`, `mean`, `std`, `count`, `q01` … `q99`.
//! * `meta/tasks.parquet` — `task_index` with the task string as the pandas index.
//! * `meta/episodes/chunk-000/file-000.parquet` — per episode LeRobot's bookkeeping
//!   (`episode_index`, `tasks`, `length`, `data/chunk_index`, `data/file_index`,
//!   `dataset_from_index`, `dataset_to_index`, `meta/episodes/*`), its `stats/<feature>/<stat>`
//!   and corral's tags (`corral_episode_id`, `operator_id`, `proficiency`, `task_id`,
//!   `instruction`, `success`, `outcome`, `seed`, `session_id`, `worker_id`, `lockstep`).

use std::collections::HashMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    Array, ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array,
    RecordBatch, StringArray, StructArray, UInt64Array,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

use crate::frames::{self, Frames, Layout, SourceOptions, camera_image, task_string};
use crate::stats::{ImageStats, STAT_NAMES, Summary, VectorStats};
use crate::{ExportError, ExportSummary};

/// The LeRobot dataset format version written.
pub const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's `chunks_size`: files per chunk directory.
pub const CHUNKS_SIZE: u64 = 1000;
/// Path of the single data file, relative to the output directory.
pub const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
/// Path of the single episodes metadata file.
pub const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";
/// Path of the tasks table.
pub const TASKS_FILE: &str = "meta/tasks.parquet";

/// Options of a LeRobot export.
#[derive(Debug, Clone, Default)]
pub struct LeRobotOptions {
    /// Episode selection and action view.
    pub source: SourceOptions,
    /// Frames per second written as `fps` (timestamps are `frame_index / fps`); default: the
    /// episodes' control rate, which must then be the same for all.
    pub fps: Option<f64>,
}

/// The numeric features with per-frame values, in column order.
const VECTOR_FEATURES: [&str; 3] = [
    "observation.state",
    "observation.environment_state",
    "action",
];
/// LeRobot's bookkeeping columns, every one `(1,)`.
const INDEX_FEATURES: [&str; 4] = ["frame_index", "episode_index", "index", "task_index"];

fn parquet_err(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Parquet {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

fn item_field(dtype: DataType) -> Arc<Field> {
    Arc::new(Field::new("item", dtype, true))
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn image_key(camera: &str) -> String {
    format!("observation.images.{camera}")
}

/// Widths of the vector features present in `layout` (a task without objects has no
/// `observation.environment_state`).
fn vector_features(layout: &Layout) -> Vec<(&'static str, &[String])> {
    let all: [(&str, &[String]); 3] = [
        (VECTOR_FEATURES[0], &layout.state_names),
        (VECTOR_FEATURES[1], &layout.object_names),
        (VECTOR_FEATURES[2], &layout.action_names),
    ];
    all.into_iter().filter(|(_, n)| !n.is_empty()).collect()
}

fn data_schema(layout: &Layout) -> Arc<Schema> {
    let mut fields = Vec::new();
    for (key, names) in vector_features(layout) {
        let width = i32::try_from(names.len()).unwrap_or(i32::MAX);
        fields.push(Field::new(
            key,
            DataType::FixedSizeList(item_field(DataType::Float32), width),
            true,
        ));
    }
    fields.push(Field::new("next.reward", DataType::Float32, true));
    fields.push(Field::new("next.done", DataType::Boolean, true));
    fields.push(Field::new("next.success", DataType::Boolean, true));
    for camera in &layout.cameras {
        fields.push(Field::new(
            image_key(&camera.name),
            DataType::Struct(image_fields()),
            true,
        ));
    }
    fields.push(Field::new("timestamp", DataType::Float32, true));
    for key in INDEX_FEATURES {
        fields.push(Field::new(key, DataType::Int64, true));
    }
    Arc::new(Schema::new(fields))
}

/// `info.json`'s `features`.
fn features_json(layout: &Layout) -> Value {
    let mut map = serde_json::Map::new();
    for (key, names) in vector_features(layout) {
        map.insert(
            key.to_owned(),
            json!({"dtype": "float32", "shape": [names.len()], "names": names}),
        );
    }
    map.insert(
        "next.reward".into(),
        json!({"dtype": "float32", "shape": [1], "names": null}),
    );
    for key in ["next.done", "next.success"] {
        map.insert(
            key.into(),
            json!({"dtype": "bool", "shape": [1], "names": null}),
        );
    }
    for camera in &layout.cameras {
        map.insert(
            image_key(&camera.name),
            json!({
                "dtype": "image",
                "shape": [camera.height, camera.width, 3],
                "names": ["height", "width", "channels"],
            }),
        );
    }
    map.insert(
        "timestamp".into(),
        json!({"dtype": "float32", "shape": [1], "names": null}),
    );
    for key in INDEX_FEATURES {
        map.insert(
            key.into(),
            json!({"dtype": "int64", "shape": [1], "names": null}),
        );
    }
    Value::Object(map)
}

fn fixed_list(values: &[f64], width: usize) -> Result<ArrayRef, String> {
    #[allow(clippy::cast_possible_truncation)]
    let floats = Float32Array::from_iter_values(values.iter().map(|v| *v as f32));
    let width = i32::try_from(width).map_err(|e| e.to_string())?;
    let list =
        FixedSizeListArray::try_new(item_field(DataType::Float32), width, Arc::new(floats), None)
            .map_err(|e| e.to_string())?;
    Ok(Arc::new(list))
}

/// Statistics of every numeric feature, for one episode or the whole export.
#[derive(Debug, Clone)]
struct FeatureStats {
    by_key: Vec<(String, VectorStats)>,
}

impl FeatureStats {
    fn new(layout: &Layout) -> Self {
        let mut by_key: Vec<(String, VectorStats)> = vector_features(layout)
            .into_iter()
            .map(|(k, n)| (k.to_owned(), VectorStats::new(n.len())))
            .collect();
        for key in ["next.reward", "timestamp"]
            .into_iter()
            .chain(INDEX_FEATURES)
        {
            by_key.push((key.to_owned(), VectorStats::new(1)));
        }
        FeatureStats { by_key }
    }

    fn push(&mut self, key: &str, rows: &[f64]) {
        if let Some((_, s)) = self.by_key.iter_mut().find(|(k, _)| k == key) {
            s.push_rows(rows);
        }
    }

    fn merge(&mut self, other: &FeatureStats) {
        for ((_, a), (_, b)) in self.by_key.iter_mut().zip(&other.by_key) {
            a.merge(b);
        }
    }

    fn summaries(&mut self) -> Vec<(String, Summary)> {
        self.by_key
            .iter_mut()
            .filter_map(|(k, s)| s.summary().map(|sum| (k.clone(), sum)))
            .collect()
    }
}

/// One row of the episodes table.
#[derive(Debug)]
struct EpisodeRow {
    meta: corral_wire::record::EpisodeMeta,
    task: String,
    from: i64,
    to: i64,
    stats: Vec<(String, Summary)>,
}

/// Exports the episodes of `dataset` that `options` select as a LeRobot v3.0 dataset in `out`
/// (which must be missing or empty). On failure the partly written output is removed.
pub fn export_lerobot(
    dataset: &Path,
    out: &Path,
    options: &LeRobotOptions,
) -> Result<ExportSummary, ExportError> {
    let source = frames::select(dataset, &options.source, true)?;
    let existed = out.exists();
    frames::prepare_output(out)?;
    let result = write_all(&source, out, options);
    if result.is_err() {
        if existed {
            if let Ok(entries) = fs::read_dir(out) {
                for entry in entries.flatten() {
                    let _ = fs::remove_dir_all(entry.path());
                }
            }
        } else {
            let _ = fs::remove_dir_all(out);
        }
    }
    result
}

fn write_all(
    source: &frames::Source,
    out: &Path,
    options: &LeRobotOptions,
) -> Result<ExportSummary, ExportError> {
    let reader = &source.reader;
    let first_meta = &source.episodes[0];
    let first = reader.read_episode(&first_meta.episode_id)?;
    let layout = Layout::of(&first, options.source.action)?;
    let fps = match options.fps {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => return Err(ExportError::Option(format!("--fps {f} must be positive"))),
        None => {
            let rate = first_meta.control_rate_hz;
            if let Some(other) = source.episodes.iter().find(|m| m.control_rate_hz != rate) {
                return Err(ExportError::Option(format!(
                    "episodes have different control rates ({} Hz in {}, {} Hz in {}); \
                     give --fps",
                    rate, first_meta.episode_id, other.control_rate_hz, other.episode_id
                )));
            }
            if !(rate.is_finite() && rate > 0.0) {
                return Err(ExportError::episode(
                    &first_meta.episode_id,
                    format!("control rate {rate} Hz is not positive; give --fps"),
                ));
            }
            rate
        }
    };

    let data_path = out.join(DATA_FILE);
    create_parent(&data_path)?;
    let schema = data_schema(&layout);
    let file = File::create(&data_path).map_err(|e| ExportError::io(&data_path, e))?;
    let mut writer = ArrowWriter::try_new(file, schema.clone(), Some(zstd_props(None)))
        .map_err(|e| parquet_err(&data_path, e))?;

    let mut tasks: Vec<String> = Vec::new();
    let mut task_of: HashMap<String, i64> = HashMap::new();
    let mut total = FeatureStats::new(&layout);
    let mut image_stats: Vec<ImageStats> = vec![ImageStats::default(); layout.cameras.len()];
    let mut rows: Vec<EpisodeRow> = Vec::new();
    let mut index: i64 = 0;
    let mut cached = Some(first);
    for (e, meta) in source.episodes.iter().enumerate() {
        let episode = match cached.take() {
            Some(ep) => ep,
            None => reader.read_episode(&meta.episode_id)?,
        };
        let frames = layout.frames(&episode)?;
        let task = task_string(meta).to_owned();
        let next = i64::try_from(tasks.len()).unwrap_or(i64::MAX);
        let task_index = *task_of.entry(task.clone()).or_insert_with(|| {
            tasks.push(task.clone());
            next
        });
        let episode_index = i64::try_from(e).unwrap_or(i64::MAX);
        let n = frames.len;
        let n64 = i64::try_from(n).unwrap_or(i64::MAX);
        let mut ep_stats = FeatureStats::new(&layout);
        let batch = episode_batch(
            &layout,
            &schema,
            &episode,
            &frames,
            fps,
            [episode_index, index, task_index],
            &mut ep_stats,
            &mut image_stats,
        )
        .map_err(|reason| ExportError::episode(&meta.episode_id, reason))?;
        writer
            .write(&batch)
            .map_err(|e| parquet_err(&data_path, e))?;
        // One row group per episode keeps memory bounded by the largest episode.
        writer.flush().map_err(|e| parquet_err(&data_path, e))?;
        total.merge(&ep_stats);
        rows.push(EpisodeRow {
            meta: meta.clone(),
            task,
            from: index,
            to: index + n64,
            stats: ep_stats.summaries(),
        });
        index += n64;
    }
    writer.close().map_err(|e| parquet_err(&data_path, e))?;

    write_tasks(&out.join(TASKS_FILE), &tasks)?;
    write_episodes(&out.join(EPISODES_FILE), &rows)?;

    let frames_total = u64::try_from(index).unwrap_or(0);
    let mut stats = serde_json::Map::new();
    for (key, summary) in total.summaries() {
        stats.insert(key, summary.to_json());
    }
    for (camera, s) in layout.cameras.iter().zip(&image_stats) {
        if let Some(v) = s.to_json(frames_total) {
            stats.insert(image_key(&camera.name), v);
        }
    }
    write_json(&out.join("meta/stats.json"), &Value::Object(stats))?;

    let fps_json = if fps.fract() == 0.0 && fps < 1e9 {
        // Whole rates are written as integers, as LeRobot writes them (exact below 2^53).
        #[allow(clippy::cast_possible_truncation)]
        let whole = fps as i64;
        json!(whole)
    } else {
        json!(fps)
    };
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": layout.embodiment,
        "total_episodes": rows.len(),
        "total_frames": frames_total,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps_json,
        "splits": {"train": format!("0:{}", rows.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": features_json(&layout),
        "corral": {
            "action_view": layout.action_view.name(),
            "software_version": corral_wire::SOFTWARE_VERSION,
        },
    });
    write_json(&out.join("meta/info.json"), &info)?;

    Ok(ExportSummary {
        files: vec![out.to_owned()],
        episodes: rows.len() as u64,
        frames: frames_total,
    })
}

#[allow(clippy::too_many_arguments)]
fn episode_batch(
    layout: &Layout,
    schema: &Arc<Schema>,
    episode: &corral_wire::worker_to_archiver::EpisodeRecord,
    frames: &Frames,
    fps: f64,
    [episode_index, first_index, task_index]: [i64; 3],
    stats: &mut FeatureStats,
    image_stats: &mut [ImageStats],
) -> Result<RecordBatch, String> {
    let n = frames.len;
    let mut columns: Vec<ArrayRef> = Vec::new();
    for (key, names) in vector_features(layout) {
        let values = match key {
            "observation.state" => &frames.state,
            "observation.environment_state" => &frames.objects,
            _ => &frames.action,
        };
        columns.push(fixed_list(values, names.len())?);
        stats.push(key, values);
    }
    #[allow(clippy::cast_possible_truncation)]
    columns.push(Arc::new(Float32Array::from_iter_values(
        frames.reward.iter().map(|r| *r as f32),
    )));
    stats.push("next.reward", &frames.reward);
    let done: Vec<bool> = (0..n).map(|i| i + 1 == n).collect();
    columns.push(Arc::new(BooleanArray::from(done)));
    columns.push(Arc::new(BooleanArray::from(frames.success.clone())));
    for (c, camera) in layout.cameras.iter().enumerate() {
        let mut bytes = Vec::with_capacity(n);
        for (i, step) in episode.steps.iter().enumerate() {
            let image = camera_image(&step.images, &camera.name)
                .ok_or_else(|| format!("step {i}: no frame from camera {}", camera.name))?;
            let rgb = frames::rgb8(image).map_err(|e| format!("step {i}, {}: {e}", camera.name))?;
            image_stats[c].push_rgb(&rgb);
            bytes.push(frames::png_bytes(image).map_err(|e| format!("step {i}: {e}"))?);
        }
        let bytes = BinaryArray::from_iter_values(bytes.iter());
        let paths = StringArray::from(vec![None::<&str>; n]);
        let image = StructArray::try_new(
            image_fields(),
            vec![Arc::new(bytes) as ArrayRef, Arc::new(paths)],
            None,
        )
        .map_err(|e| e.to_string())?;
        columns.push(Arc::new(image));
    }
    #[allow(clippy::cast_precision_loss)]
    let timestamps: Vec<f64> = (0..n).map(|i| i as f64 / fps).collect();
    #[allow(clippy::cast_possible_truncation)]
    columns.push(Arc::new(Float32Array::from_iter_values(
        timestamps.iter().map(|t| *t as f32),
    )));
    stats.push("timestamp", &timestamps);
    let frame_index: Vec<i64> = (0..i64::try_from(n).unwrap_or(0)).collect();
    let global: Vec<i64> = frame_index.iter().map(|f| first_index + f).collect();
    #[allow(clippy::cast_precision_loss)]
    let as_f64 = |v: &[i64]| v.iter().map(|x| *x as f64).collect::<Vec<f64>>();
    let episode_col = vec![episode_index; n];
    let task_col = vec![task_index; n];
    for (key, values) in [
        ("frame_index", &frame_index),
        ("episode_index", &episode_col),
        ("index", &global),
        ("task_index", &task_col),
    ] {
        stats.push(key, &as_f64(values));
        columns.push(Arc::new(Int64Array::from(values.clone())));
    }
    RecordBatch::try_new(schema.clone(), columns).map_err(|e| e.to_string())
}

fn zstd_props(key_values: Option<Vec<KeyValue>>) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_key_value_metadata(key_values)
        .build()
}

fn create_parent(path: &Path) -> Result<(), ExportError> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| ExportError::io(parent, e))?;
    }
    Ok(())
}

fn write_json(path: &Path, value: &Value) -> Result<(), ExportError> {
    create_parent(path)?;
    let text =
        serde_json::to_string_pretty(value).map_err(|e| ExportError::Option(e.to_string()))?;
    fs::write(path, text + "\n").map_err(|e| ExportError::io(path, e))
}

fn write_batch(
    path: &Path,
    batch: &RecordBatch,
    props: WriterProperties,
) -> Result<(), ExportError> {
    create_parent(path)?;
    let file = File::create(path).map_err(|e| ExportError::io(path, e))?;
    let mut writer = ArrowWriter::try_new(file, batch.schema(), Some(props))
        .map_err(|e| parquet_err(path, e))?;
    writer.write(batch).map_err(|e| parquet_err(path, e))?;
    writer.close().map_err(|e| parquet_err(path, e))?;
    Ok(())
}

/// Name pandas gives an unnamed index column.
const PANDAS_INDEX_COLUMN: &str = "__index_level_0__";

/// The pandas metadata of a frame with one `int64` column `task_index` and an unnamed string
/// index, as pyarrow writes it: with it `pandas.read_parquet` restores the task strings as the
/// index, which is how LeRobot looks tasks up (`tasks.iloc[i].name`).
fn pandas_tasks_metadata() -> String {
    json!({
        "index_columns": [PANDAS_INDEX_COLUMN],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"},
        }],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": PANDAS_INDEX_COLUMN, "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "corral", "version": corral_wire::SOFTWARE_VERSION},
        "pandas_version": "2.2.0",
    })
    .to_string()
}

fn write_tasks(path: &Path, tasks: &[String]) -> Result<(), ExportError> {
    let pandas = pandas_tasks_metadata();
    // pyarrow takes the schema metadata from the embedded arrow schema when there is one, so
    // the pandas metadata goes there as well as into the parquet key-value footer.
    let schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new(PANDAS_INDEX_COLUMN, DataType::Utf8, true),
        ],
        HashMap::from([("pandas".to_owned(), pandas.clone())]),
    ));
    let indices: Vec<i64> = (0..i64::try_from(tasks.len()).unwrap_or(0)).collect();
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from(indices)),
            Arc::new(StringArray::from_iter_values(tasks.iter())),
        ],
    )
    .map_err(|e| parquet_err(path, e))?;
    let kv = vec![KeyValue::new("pandas".to_owned(), pandas)];
    write_batch(path, &batch, zstd_props(Some(kv)))
}

/// Columns of a table being built.
#[derive(Default)]
struct Columns {
    fields: Vec<Field>,
    arrays: Vec<ArrayRef>,
}

impl Columns {
    fn push(&mut self, name: &str, array: ArrayRef) {
        self.fields
            .push(Field::new(name, array.data_type().clone(), true));
        self.arrays.push(array);
    }

    fn int(&mut self, name: &str, values: Vec<i64>) {
        self.push(name, Arc::new(Int64Array::from(values)));
    }

    fn text(&mut self, name: &str, values: impl Iterator<Item = String>) {
        self.push(name, Arc::new(StringArray::from_iter_values(values)));
    }

    fn batch(self, path: &Path) -> Result<RecordBatch, ExportError> {
        RecordBatch::try_new(Arc::new(Schema::new(self.fields)), self.arrays)
            .map_err(|e| parquet_err(path, e))
    }
}

fn write_episodes(path: &Path, rows: &[EpisodeRow]) -> Result<(), ExportError> {
    let n = rows.len();
    let mut cols = Columns::default();
    cols.int(
        "episode_index",
        (0..i64::try_from(n).unwrap_or(0)).collect(),
    );
    let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(item_field(DataType::Utf8));
    for row in rows {
        tasks.values().append_value(&row.task);
        tasks.append(true);
    }
    cols.push("tasks", Arc::new(tasks.finish()));
    cols.int("length", rows.iter().map(|r| r.to - r.from).collect());
    cols.int("data/chunk_index", vec![0; n]);
    cols.int("data/file_index", vec![0; n]);
    cols.int("dataset_from_index", rows.iter().map(|r| r.from).collect());
    cols.int("dataset_to_index", rows.iter().map(|r| r.to).collect());
    cols.int("meta/episodes/chunk_index", vec![0; n]);
    cols.int("meta/episodes/file_index", vec![0; n]);

    // Per-episode statistics, `stats/<feature>/<stat>`, for every feature the first episode
    // has (every episode has the same features).
    if let Some(first) = rows.first() {
        for (f, (key, _)) in first.stats.iter().enumerate() {
            for stat in STAT_NAMES {
                let name = format!("stats/{key}/{stat}");
                if stat == "count" {
                    let mut b = ListBuilder::new(Int64Builder::new())
                        .with_field(item_field(DataType::Int64));
                    for row in rows {
                        let count = row.stats.get(f).map_or(0, |(_, s)| s.count);
                        b.values()
                            .append_value(i64::try_from(count).unwrap_or(i64::MAX));
                        b.append(true);
                    }
                    cols.push(&name, Arc::new(b.finish()));
                } else {
                    let mut b = ListBuilder::new(Float64Builder::new())
                        .with_field(item_field(DataType::Float64));
                    for row in rows {
                        let values = row
                            .stats
                            .get(f)
                            .and_then(|(_, s)| s.values.iter().find(|(k, _)| *k == stat))
                            .map_or(&[][..], |(_, v)| v.as_slice());
                        b.values().append_slice(values);
                        b.append(true);
                    }
                    cols.push(&name, Arc::new(b.finish()));
                }
            }
        }
    }

    let meta = || rows.iter().map(|r| &r.meta);
    cols.text("corral_episode_id", meta().map(|m| m.episode_id.clone()));
    cols.text("operator_id", meta().map(|m| m.operator_id.clone()));
    cols.text("proficiency", meta().map(|m| m.proficiency.clone()));
    cols.text("task_id", meta().map(|m| m.task_id.clone()));
    cols.text("instruction", meta().map(|m| m.instruction.clone()));
    cols.text(
        "outcome",
        meta().map(|m| format!("{:?}", m.outcome).to_lowercase()),
    );
    cols.text("session_id", meta().map(|m| m.session_id.clone()));
    cols.text("worker_id", meta().map(|m| m.worker_id.clone()));
    cols.push(
        "success",
        Arc::new(BooleanArray::from(
            meta().map(|m| m.success).collect::<Vec<_>>(),
        )),
    );
    cols.push(
        "lockstep",
        Arc::new(BooleanArray::from(
            meta().map(|m| m.lockstep).collect::<Vec<_>>(),
        )),
    );
    cols.push(
        "seed",
        Arc::new(UInt64Array::from(
            meta().map(|m| m.seed).collect::<Vec<_>>(),
        )),
    );
    let batch = cols.batch(path)?;
    write_batch(path, &batch, zstd_props(None))
}

/// Paths of the files a LeRobot export writes, relative to its root.
pub fn written_files() -> [PathBuf; 5] {
    [
        PathBuf::from(DATA_FILE),
        PathBuf::from(EPISODES_FILE),
        PathBuf::from(TASKS_FILE),
        PathBuf::from("meta/info.json"),
        PathBuf::from("meta/stats.json"),
    ]
}
