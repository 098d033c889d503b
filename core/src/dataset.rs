//! The trajectory dataset, in LeRobot's v3.0 layout:
//!
//! ```text
//! root/meta/info.json                          features, fps, totals, path templates
//! root/meta/stats.json                         per-feature min/max/mean/std
//! root/meta/tasks.parquet                      task_index, task (the strategy tuple)
//! root/meta/episodes/chunk-000/file-000.parquet  one row per episode (+ our metadata)
//! root/data/chunk-000/file-000.parquet         one row per frame
//! ```
//!
//! A dataset is written into `root.partial/` and renamed into place only when complete, so
//! an interrupted collection never looks finished; `open` refuses a partial one.

use crate::obs::{ActionLayout, ObservationLayout};
use arrow_array::builder::{BinaryBuilder, StringBuilder};
use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const CODEBASE_VERSION: &str = "v3.0";
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const EPISODES_PATH: &str = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const GOAL_DIM: usize = ObservationLayout::POSE;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path} is an incomplete dataset (its collection was interrupted): collect it again")]
    Partial { path: String },
    #[error("{path}: not a dataset (no meta/info.json)")]
    Missing { path: String },
    #[error("{path}: {message}")]
    Format { path: String, message: String },
}

fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io { path: path.display().to_string(), message: e.to_string() }
}

fn fmt_err(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Format { path: path.display().to_string(), message: e.to_string() }
}

/// Per-episode metadata, stored in the episodes table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    pub episode_index: usize,
    pub scene: String,
    pub seed: u64,
    /// The strategy tuple, e.g. `right<book, edge>`; also the episode's task.
    pub strategy: String,
    pub noise_std: f64,
    pub mistake: String,
    pub success: bool,
    pub distance_error: f64,
    pub episode_return: f64,
    pub lift_height: f64,
    pub length: usize,
    /// Global index of the first frame.
    pub from_index: usize,
}

/// One episode's frames, as written.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    pub meta: EpisodeMeta,
    pub states: Vec<[f32; ObservationLayout::DIM]>,
    pub goals: Vec<[f32; GOAL_DIM]>,
    pub actions: Vec<[f32; ActionLayout::DIM]>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    /// PNG bytes per frame, when images were collected.
    pub images: Option<Vec<Vec<u8>>>,
}

impl EpisodeRecord {
    /// Undiscounted return-to-go per frame: the rewards from this frame to the end.
    pub fn returns_to_go(&self) -> Vec<f32> {
        returns_to_go(&self.rewards)
    }
}

/// Undiscounted return-to-go of a reward sequence: R_t = Σ_{k ≥ t} r_k (summed in f64).
pub fn returns_to_go(rewards: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; rewards.len()];
    let mut acc = 0.0f64;
    for i in (0..rewards.len()).rev() {
        acc += rewards[i] as f64;
        out[i] = acc as f32;
    }
    out
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureInfo {
    pub dtype: String,
    pub shape: Vec<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    pub codebase_version: String,
    pub robot_type: String,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    pub chunks_size: usize,
    pub fps: f64,
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    pub episodes_path: String,
    pub video_path: Option<String>,
    pub features: BTreeMap<String, FeatureInfo>,
    /// Our additions: the scene and the image camera/size, if any.
    pub scene: String,
    #[serde(default)]
    pub image_camera: Option<String>,
    #[serde(default)]
    pub image_size: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: usize,
}

impl FeatureStats {
    fn of(rows: &[&[f32]]) -> Self {
        let d = rows.first().map(|r| r.len()).unwrap_or(0);
        let n = rows.len();
        let mut min = vec![f64::INFINITY; d];
        let mut max = vec![f64::NEG_INFINITY; d];
        let mut sum = vec![0.0; d];
        let mut sq = vec![0.0; d];
        for r in rows {
            for (j, &v) in r.iter().enumerate() {
                let v = v as f64;
                min[j] = min[j].min(v);
                max[j] = max[j].max(v);
                sum[j] += v;
                sq[j] += v * v;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n.max(1) as f64).collect();
        let std = sq.iter().zip(&mean).map(|(s, m)| (s / n.max(1) as f64 - m * m).max(0.0).sqrt()).collect();
        Self { min, max, mean, std, count: n }
    }
}

fn features(images: Option<usize>) -> BTreeMap<String, FeatureInfo> {
    let f = |dtype: &str, shape: Vec<usize>, names: Option<Vec<String>>| FeatureInfo { dtype: dtype.into(), shape, names };
    let mut m = BTreeMap::new();
    m.insert("observation.state".into(), f("float32", vec![ObservationLayout::DIM], Some(ObservationLayout::component_names())));
    m.insert("observation.goal".into(), f("float32", vec![GOAL_DIM], Some(ObservationLayout::POSE_COMPONENTS.iter().map(|s| s.to_string()).collect())));
    m.insert("action".into(), f("float32", vec![ActionLayout::DIM], Some(ActionLayout::NAMES.iter().map(|s| s.to_string()).collect())));
    m.insert("next.reward".into(), f("float32", vec![1], None));
    m.insert("next.done".into(), f("bool", vec![1], None));
    m.insert("return_to_go".into(), f("float32", vec![1], None));
    m.insert("timestamp".into(), f("float32", vec![1], None));
    m.insert("frame_index".into(), f("int64", vec![1], None));
    m.insert("episode_index".into(), f("int64", vec![1], None));
    m.insert("index".into(), f("int64", vec![1], None));
    m.insert("task_index".into(), f("int64", vec![1], None));
    if let Some(s) = images {
        m.insert("observation.images.front".into(), f("image", vec![s, s, 3], Some(vec!["height".into(), "width".into(), "channels".into()])));
    }
    m
}

fn fixed_list(values: Vec<f32>, width: usize) -> ArrayRef {
    let field = Arc::new(Field::new("item", DataType::Float32, false));
    Arc::new(FixedSizeListArray::new(field, width as i32, Arc::new(Float32Array::from(values)), None))
}

fn image_struct_type() -> DataType {
    DataType::Struct(Fields::from(vec![Field::new("bytes", DataType::Binary, true), Field::new("path", DataType::Utf8, true)]))
}

fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<(), DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let file = std::fs::File::create(path).map_err(|e| io(path, e))?;
    let props = parquet::file::properties::WriterProperties::builder().set_compression(parquet::basic::Compression::SNAPPY).build();
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(|e| io(path, e))?;
    w.write(batch).map_err(|e| io(path, e))?;
    w.close().map_err(|e| io(path, e))?;
    Ok(())
}

fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| fmt_err(path, e))?.build().map_err(|e| fmt_err(path, e))?;
    reader.collect::<Result<Vec<_>, _>>().map_err(|e| fmt_err(path, e))
}

/// The marker a dataset carries while it is being written.
pub const PARTIAL_MARKER: &str = "COLLECTING";

pub fn partial_dir(root: &Path) -> PathBuf {
    let mut s = root.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Marks the start of a collection: `root.partial/` with the marker and the job's config.
/// Until [`write_dataset`] renames it into place, `root` does not look like a dataset.
pub fn begin_dataset(root: &Path, config: &serde_json::Value) -> Result<(), DatasetError> {
    let tmp = partial_dir(root);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    std::fs::write(tmp.join(PARTIAL_MARKER), "collection in progress; an interrupted one is never complete\n").map_err(|e| io(&tmp, e))?;
    std::fs::write(tmp.join("config.json"), serde_json::to_string_pretty(config).unwrap()).map_err(|e| io(&tmp, e))?;
    Ok(())
}

/// Writes a whole dataset atomically: into `root.partial/`, then renamed to `root`
/// (replacing an older dataset there). `config` (the job's config) is saved beside it.
pub fn write_dataset(
    root: &Path,
    scene: &str,
    fps: f64,
    image: Option<(&str, usize)>,
    episodes: &[EpisodeRecord],
    config: &serde_json::Value,
) -> Result<DatasetInfo, DatasetError> {
    let tmp = partial_dir(root);
    if !tmp.join(PARTIAL_MARKER).exists() {
        begin_dataset(root, config)?;
    }

    // Tasks: one per distinct strategy, in order of first appearance.
    let mut tasks: Vec<String> = Vec::new();
    for e in episodes {
        if !tasks.contains(&e.meta.strategy) {
            tasks.push(e.meta.strategy.clone());
        }
    }
    let total_frames: usize = episodes.iter().map(|e| e.states.len()).sum();

    // Frames.
    let (mut state, mut goal, mut action) = (Vec::new(), Vec::new(), Vec::new());
    let (mut reward, mut done, mut rtg, mut ts) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut frame_index, mut episode_index, mut index, mut task_index) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut images = BinaryBuilder::new();
    let mut image_paths = StringBuilder::new();
    let mut global = 0i64;
    for e in episodes {
        let n = e.states.len();
        if e.goals.len() != n || e.actions.len() != n || e.rewards.len() != n || e.dones.len() != n {
            return Err(fmt_err(root, format!("episode {} has columns of different lengths", e.meta.episode_index)));
        }
        let t = tasks.iter().position(|s| *s == e.meta.strategy).unwrap() as i64;
        let r = e.returns_to_go();
        for i in 0..n {
            state.extend_from_slice(&e.states[i]);
            goal.extend_from_slice(&e.goals[i]);
            action.extend_from_slice(&e.actions[i]);
            reward.push(e.rewards[i]);
            done.push(e.dones[i]);
            rtg.push(r[i]);
            ts.push((i as f64 / fps) as f32);
            frame_index.push(i as i64);
            episode_index.push(e.meta.episode_index as i64);
            index.push(global);
            task_index.push(t);
            global += 1;
            if image.is_some() {
                let png = e.images.as_ref().and_then(|v| v.get(i));
                match png {
                    Some(b) => images.append_value(b),
                    None => images.append_null(),
                }
                image_paths.append_null();
            }
        }
    }
    let mut fields = vec![
        Field::new("observation.state", DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, false)), ObservationLayout::DIM as i32), false),
        Field::new("observation.goal", DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, false)), GOAL_DIM as i32), false),
        Field::new("action", DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, false)), ActionLayout::DIM as i32), false),
        Field::new("next.reward", DataType::Float32, false),
        Field::new("next.done", DataType::Boolean, false),
        Field::new("return_to_go", DataType::Float32, false),
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
    ];
    let mut cols: Vec<ArrayRef> = vec![
        fixed_list(state.clone(), ObservationLayout::DIM),
        fixed_list(goal, GOAL_DIM),
        fixed_list(action.clone(), ActionLayout::DIM),
        Arc::new(Float32Array::from(reward.clone())),
        Arc::new(BooleanArray::from(done)),
        Arc::new(Float32Array::from(rtg.clone())),
        Arc::new(Float32Array::from(ts)),
        Arc::new(Int64Array::from(frame_index)),
        Arc::new(Int64Array::from(episode_index)),
        Arc::new(Int64Array::from(index)),
        Arc::new(Int64Array::from(task_index)),
    ];
    if image.is_some() {
        fields.push(Field::new("observation.images.front", image_struct_type(), true));
        let DataType::Struct(sub) = image_struct_type() else { unreachable!() };
        let s = StructArray::new(sub, vec![Arc::new(images.finish()) as ArrayRef, Arc::new(image_paths.finish()) as ArrayRef], None);
        cols.push(Arc::new(s));
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema, cols).map_err(|e| fmt_err(root, e))?;
    write_parquet(&tmp.join("data/chunk-000/file-000.parquet"), &batch)?;

    // Episodes.
    let ep = |f: &dyn Fn(&EpisodeMeta) -> f64| Arc::new(Float64Array::from(episodes.iter().map(|e| f(&e.meta)).collect::<Vec<_>>())) as ArrayRef;
    let int = |f: &dyn Fn(&EpisodeMeta) -> i64| Arc::new(Int64Array::from(episodes.iter().map(|e| f(&e.meta)).collect::<Vec<_>>())) as ArrayRef;
    let strs = |f: &dyn Fn(&EpisodeMeta) -> String| Arc::new(StringArray::from(episodes.iter().map(|e| f(&e.meta)).collect::<Vec<_>>())) as ArrayRef;
    let task_lists = {
        let values = StringArray::from(episodes.iter().map(|e| e.meta.strategy.clone()).collect::<Vec<_>>());
        let offs = arrow_buffer::OffsetBuffer::<i32>::from_lengths(std::iter::repeat_n(1, episodes.len()));
        Arc::new(ListArray::new(Arc::new(Field::new("item", DataType::Utf8, true)), offs, Arc::new(values), None)) as ArrayRef
    };
    let mut from = 0usize;
    let from_idx: Vec<i64> = episodes
        .iter()
        .map(|e| {
            let f = from;
            from += e.states.len();
            f as i64
        })
        .collect();
    let ep_fields = vec![
        Field::new("episode_index", DataType::Int64, false),
        Field::new("tasks", DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))), false),
        Field::new("length", DataType::Int64, false),
        Field::new("data/chunk_index", DataType::Int64, false),
        Field::new("data/file_index", DataType::Int64, false),
        Field::new("dataset_from_index", DataType::Int64, false),
        Field::new("dataset_to_index", DataType::Int64, false),
        Field::new("scene", DataType::Utf8, false),
        Field::new("seed", DataType::Int64, false),
        Field::new("strategy", DataType::Utf8, false),
        Field::new("noise_std", DataType::Float64, false),
        Field::new("mistake", DataType::Utf8, false),
        Field::new("success", DataType::Boolean, false),
        Field::new("distance_error", DataType::Float64, false),
        Field::new("episode_return", DataType::Float64, false),
        Field::new("lift_height", DataType::Float64, false),
    ];
    let ep_cols: Vec<ArrayRef> = vec![
        int(&|m| m.episode_index as i64),
        task_lists,
        int(&|m| m.length as i64),
        int(&|_| 0),
        int(&|_| 0),
        Arc::new(Int64Array::from(from_idx.clone())),
        Arc::new(Int64Array::from(from_idx.iter().zip(episodes).map(|(f, e)| f + e.states.len() as i64).collect::<Vec<_>>())),
        strs(&|m| m.scene.clone()),
        int(&|m| m.seed as i64),
        strs(&|m| m.strategy.clone()),
        ep(&|m| m.noise_std),
        strs(&|m| m.mistake.clone()),
        Arc::new(BooleanArray::from(episodes.iter().map(|e| e.meta.success).collect::<Vec<_>>())),
        ep(&|m| m.distance_error),
        ep(&|m| m.episode_return),
        ep(&|m| m.lift_height),
    ];
    let batch = RecordBatch::try_new(Arc::new(Schema::new(ep_fields)), ep_cols).map_err(|e| fmt_err(root, e))?;
    write_parquet(&tmp.join("meta/episodes/chunk-000/file-000.parquet"), &batch)?;

    // Tasks.
    let batch = RecordBatch::try_new(
        Arc::new(Schema::new(vec![Field::new("task_index", DataType::Int64, false), Field::new("task", DataType::Utf8, false)])),
        vec![Arc::new(Int64Array::from((0..tasks.len() as i64).collect::<Vec<_>>())), Arc::new(StringArray::from(tasks.clone()))],
    )
    .map_err(|e| fmt_err(root, e))?;
    write_parquet(&tmp.join("meta/tasks.parquet"), &batch)?;

    // Stats.
    fn rows(v: &[f32], w: usize) -> Vec<&[f32]> {
        v.chunks(w).collect()
    }
    let mut stats = BTreeMap::new();
    stats.insert("observation.state".to_string(), FeatureStats::of(&rows(&state, ObservationLayout::DIM)));
    stats.insert("action".to_string(), FeatureStats::of(&rows(&action, ActionLayout::DIM)));
    stats.insert("next.reward".to_string(), FeatureStats::of(&rows(&reward, 1)));
    stats.insert("return_to_go".to_string(), FeatureStats::of(&rows(&rtg, 1)));
    write_json(&tmp.join("meta/stats.json"), &stats)?;

    let info = DatasetInfo {
        codebase_version: CODEBASE_VERSION.into(),
        robot_type: "panda".into(),
        total_episodes: episodes.len(),
        total_frames,
        total_tasks: tasks.len(),
        chunks_size: 1000,
        fps,
        splits: BTreeMap::from([("train".to_string(), format!("0:{}", episodes.len()))]),
        data_path: DATA_PATH.into(),
        episodes_path: EPISODES_PATH.into(),
        video_path: None,
        features: features(image.map(|i| i.1)),
        scene: scene.into(),
        image_camera: image.map(|i| i.0.to_string()),
        image_size: image.map(|i| i.1),
    };
    // info.json last: its presence (with the marker gone) is what makes a dataset complete.
    write_json(&tmp.join("meta/info.json"), &info)?;
    std::fs::remove_file(tmp.join(PARTIAL_MARKER)).map_err(|e| io(&tmp, e))?;
    if root.exists() {
        std::fs::remove_dir_all(root).map_err(|e| io(root, e))?;
    }
    std::fs::rename(&tmp, root).map_err(|e| io(root, e))?;
    Ok(info)
}

fn write_json<T: Serialize>(p: &Path, v: &T) -> Result<(), DatasetError> {
    std::fs::write(p, serde_json::to_string_pretty(v).expect("serializable")).map_err(|e| io(p, e))
}

/// A dataset read back into memory.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub info: DatasetInfo,
    pub stats: BTreeMap<String, FeatureStats>,
    pub episodes: Vec<EpisodeMeta>,
    pub tasks: Vec<String>,
    /// Row-major frames: states (DIM per frame), actions (6), rtg and rewards (1).
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub rtg: Vec<f32>,
    pub rewards: Vec<f32>,
}

fn col<'a, T: 'static>(b: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a T, DatasetError> {
    b.column_by_name(name)
        .ok_or_else(|| fmt_err(path, format!("no column '{name}'")))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| fmt_err(path, format!("column '{name}' has an unexpected type")))
}

fn fixed_values(b: &RecordBatch, name: &str, width: usize, path: &Path) -> Result<Vec<f32>, DatasetError> {
    let a: &FixedSizeListArray = col(b, name, path)?;
    if a.value_length() as usize != width {
        return Err(fmt_err(path, format!("'{name}' has width {}, expected {width}", a.value_length())));
    }
    let v = a.values().as_any().downcast_ref::<Float32Array>().ok_or_else(|| fmt_err(path, format!("'{name}' is not float32")))?;
    let off = a.offset() * width;
    Ok(v.values()[off..off + a.len() * width].to_vec())
}

impl Dataset {
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        if root.join(PARTIAL_MARKER).exists() {
            return Err(DatasetError::Partial { path: root.display().to_string() });
        }
        let info_path = root.join("meta/info.json");
        if !info_path.exists() {
            if partial_dir(root).exists() {
                return Err(DatasetError::Partial { path: root.display().to_string() });
            }
            return Err(DatasetError::Missing { path: root.display().to_string() });
        }
        let info: DatasetInfo =
            serde_json::from_str(&std::fs::read_to_string(&info_path).map_err(|e| io(&info_path, e))?).map_err(|e| fmt_err(&info_path, e))?;
        let sp = root.join("meta/stats.json");
        let stats = serde_json::from_str(&std::fs::read_to_string(&sp).map_err(|e| io(&sp, e))?).map_err(|e| fmt_err(&sp, e))?;

        let tp = root.join("meta/tasks.parquet");
        let mut tasks = Vec::new();
        for b in read_parquet(&tp)? {
            let t: &StringArray = col(&b, "task", &tp)?;
            tasks.extend((0..t.len()).map(|i| t.value(i).to_string()));
        }

        let ep_path = root.join("meta/episodes/chunk-000/file-000.parquet");
        let mut episodes = Vec::new();
        for b in read_parquet(&ep_path)? {
            let idx: &Int64Array = col(&b, "episode_index", &ep_path)?;
            let len: &Int64Array = col(&b, "length", &ep_path)?;
            let from: &Int64Array = col(&b, "dataset_from_index", &ep_path)?;
            let scene: &StringArray = col(&b, "scene", &ep_path)?;
            let seed: &Int64Array = col(&b, "seed", &ep_path)?;
            let strat: &StringArray = col(&b, "strategy", &ep_path)?;
            let noise: &Float64Array = col(&b, "noise_std", &ep_path)?;
            let mistake: &StringArray = col(&b, "mistake", &ep_path)?;
            let success: &BooleanArray = col(&b, "success", &ep_path)?;
            let dist: &Float64Array = col(&b, "distance_error", &ep_path)?;
            let ret: &Float64Array = col(&b, "episode_return", &ep_path)?;
            let lift: &Float64Array = col(&b, "lift_height", &ep_path)?;
            for i in 0..b.num_rows() {
                episodes.push(EpisodeMeta {
                    episode_index: idx.value(i) as usize,
                    scene: scene.value(i).into(),
                    seed: seed.value(i) as u64,
                    strategy: strat.value(i).into(),
                    noise_std: noise.value(i),
                    mistake: mistake.value(i).into(),
                    success: success.value(i),
                    distance_error: dist.value(i),
                    episode_return: ret.value(i),
                    lift_height: lift.value(i),
                    length: len.value(i) as usize,
                    from_index: from.value(i) as usize,
                });
            }
        }

        let dp = root.join("data/chunk-000/file-000.parquet");
        let (mut states, mut actions, mut rtg, mut rewards) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for b in read_parquet(&dp)? {
            states.extend(fixed_values(&b, "observation.state", ObservationLayout::DIM, &dp)?);
            actions.extend(fixed_values(&b, "action", ActionLayout::DIM, &dp)?);
            rtg.extend_from_slice(col::<Float32Array>(&b, "return_to_go", &dp)?.values());
            rewards.extend_from_slice(col::<Float32Array>(&b, "next.reward", &dp)?.values());
        }
        let frames = rtg.len();
        if frames != info.total_frames || episodes.len() != info.total_episodes {
            return Err(fmt_err(
                root,
                format!("info.json says {} episodes / {} frames, the tables hold {} / {}", info.total_episodes, info.total_frames, episodes.len(), frames),
            ));
        }
        Ok(Self { root: root.to_path_buf(), info, stats, episodes, tasks, states, actions, rtg, rewards })
    }

    pub fn frames(&self) -> usize {
        self.rtg.len()
    }

    pub fn state(&self, frame: usize) -> &[f32] {
        &self.states[frame * ObservationLayout::DIM..(frame + 1) * ObservationLayout::DIM]
    }

    pub fn action(&self, frame: usize) -> &[f32] {
        &self.actions[frame * ActionLayout::DIM..(frame + 1) * ActionLayout::DIM]
    }

    /// Episodes whose strategy tuple is `strategy` (all when None).
    pub fn episodes_with(&self, strategy: Option<&str>) -> Vec<&EpisodeMeta> {
        self.episodes.iter().filter(|e| strategy.is_none_or(|s| e.strategy == s)).collect()
    }

    pub fn success_rate(&self) -> f64 {
        self.episodes.iter().filter(|e| e.success).count() as f64 / self.episodes.len().max(1) as f64
    }

    /// Training windows: for every frame t of the chosen episodes, the observations
    /// t-T_o+1..=t and the actions t-T_o+1..t-T_o+T_p (edge-padded at both ends), with the
    /// return-to-go over the observation steps.
    pub fn windows(&self, obs_horizon: usize, pred_horizon: usize, strategy: Option<&str>) -> Vec<Window> {
        let mut out = Vec::new();
        for e in self.episodes_with(strategy) {
            let (a, n) = (e.from_index, e.length);
            let clamp = |i: isize| a + (i.max(0) as usize).min(n - 1);
            for t in 0..n as isize {
                let start = t - obs_horizon as isize + 1;
                let obs_frames: Vec<usize> = (0..obs_horizon as isize).map(|k| clamp(start + k)).collect();
                let act_frames: Vec<usize> = (0..pred_horizon as isize).map(|k| clamp(start + k)).collect();
                out.push(Window { episode: e.episode_index, t: t as usize, obs_frames, act_frames });
            }
        }
        out
    }
}

/// Frame indices of one training sample (see [`Dataset::windows`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub episode: usize,
    pub t: usize,
    pub obs_frames: Vec<usize>,
    pub act_frames: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(index: usize, len: usize, success: bool, strategy: &str) -> EpisodeRecord {
        let f = |i: usize, k: usize| (index * 1000 + i * 10 + k) as f32 * 0.001;
        EpisodeRecord {
            meta: EpisodeMeta {
                episode_index: index,
                scene: "basic".into(),
                seed: 42 + index as u64,
                strategy: strategy.into(),
                noise_std: 0.1 * index as f64,
                mistake: if success { "none".into() } else { "short_push".into() },
                success,
                distance_error: 0.5 * index as f64,
                episode_return: if success { 9.0 } else { -11.0 },
                lift_height: if success { 0.14 } else { 0.0 },
                length: len,
                from_index: 0,
            },
            states: (0..len).map(|i| std::array::from_fn(|k| f(i, k))).collect(),
            goals: (0..len).map(|i| std::array::from_fn(|k| f(i, k + 100))).collect(),
            actions: (0..len).map(|i| std::array::from_fn(|k| f(i, k) - 0.5)).collect(),
            rewards: (0..len)
                .map(|i| {
                    if i + 1 == len {
                        if success {
                            10.0
                        } else {
                            -10.0
                        }
                    } else {
                        -0.1
                    }
                })
                .collect(),
            dones: (0..len).map(|i| i + 1 == len).collect(),
            images: None,
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dexdiff-ds-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_written_dataset_reads_back_with_the_same_numbers() {
        let root = tmp("roundtrip");
        let eps = vec![episode(0, 5, true, "right<book, edge>"), episode(1, 3, false, "left<book, wall>"), episode(2, 4, true, "right<book, edge>")];
        let info = write_dataset(&root, "basic", 2.0, None, &eps, &serde_json::json!({"seed": 1})).unwrap();
        assert_eq!((info.total_episodes, info.total_frames, info.total_tasks), (3, 12, 2));
        let ds = Dataset::open(&root).unwrap();
        assert_eq!(ds.tasks, vec!["right<book, edge>", "left<book, wall>"]);
        let mut frame = 0;
        for (e, m) in eps.iter().zip(&ds.episodes) {
            assert_eq!(m.from_index, frame);
            let mut expected = e.meta.clone();
            expected.from_index = frame;
            assert_eq!(*m, expected);
            let rtg = e.returns_to_go();
            for i in 0..e.states.len() {
                assert_eq!(ds.state(frame + i), &e.states[i]);
                assert_eq!(ds.action(frame + i), &e.actions[i]);
                assert_eq!(ds.rtg[frame + i], rtg[i]);
                assert_eq!(ds.rewards[frame + i], e.rewards[i]);
            }
            frame += e.states.len();
        }
        // Return-to-go is the undiscounted sum of the rewards still to come.
        assert!((ds.rtg[0] - (10.0 - 0.4)).abs() < 1e-5);
        assert!(root.join("config.json").exists() && !partial_dir(&root).exists());
        assert_eq!(ds.episodes_with(Some("left<book, wall>")).len(), 1);
        assert!((ds.success_rate() - 2.0 / 3.0).abs() < 1e-12);
        let s = &ds.stats["action"];
        assert_eq!(s.count, 12);
    }

    #[test]
    fn windows_are_edge_padded_and_filtered_by_strategy() {
        let root = tmp("windows");
        let eps = vec![episode(0, 4, true, "a<x, edge>"), episode(1, 3, true, "b<x, wall>")];
        write_dataset(&root, "basic", 2.0, None, &eps, &serde_json::json!({})).unwrap();
        let ds = Dataset::open(&root).unwrap();
        let w = ds.windows(2, 4, Some("b<x, wall>"));
        assert_eq!(w.len(), 3);
        // Episode 1 spans frames 4..7: the first window repeats its first frame, the last
        // repeats its last frame.
        assert_eq!(w[0].obs_frames, vec![4, 4]);
        assert_eq!(w[0].act_frames, vec![4, 4, 5, 6]);
        assert_eq!(w[2].obs_frames, vec![5, 6]);
        assert_eq!(w[2].act_frames, vec![5, 6, 6, 6]);
        assert_eq!(ds.windows(2, 4, None).len(), 7);
    }

    #[test]
    fn an_interrupted_collection_is_refused() {
        let root = tmp("partial");
        begin_dataset(&root, &serde_json::json!({})).unwrap();
        let e = Dataset::open(&root).unwrap_err();
        assert!(matches!(e, DatasetError::Partial { .. }), "{e}");
        assert!(e.to_string().contains("incomplete"));
        // Finishing it makes it whole.
        write_dataset(&root, "basic", 2.0, None, &[episode(0, 2, true, "a<x, edge>")], &serde_json::json!({})).unwrap();
        assert_eq!(Dataset::open(&root).unwrap().frames(), 2);
        let e = Dataset::open(&tmp("nothing-here")).unwrap_err();
        assert!(matches!(e, DatasetError::Missing { .. }));
    }
}
