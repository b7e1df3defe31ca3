//! Writes a small sample dataset, for trying `tests/read_dataset.py`, Foxglove or
//! `corral dataset info` on real files.
//!
//! ```text
//! cargo run -p corral-dataset --example write_sample -- /tmp/sample-ds [--crash]
//! ```
//!
//! Six episodes by three operators over several small shards, with camera frames, poses and
//! every action kind. With `--crash`, a second session commits two more episodes and then dies
//! without finishing its shard, leaving a torn tail of garbage after its last commit.

#[path = "../tests/it/fixtures.rs"]
mod fixtures;

use std::io::Write;
use std::path::PathBuf;

use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};
use fixtures::Spec;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let Some(dir) = args.next().map(PathBuf::from) else {
        return Err("usage: write_sample DIR [--crash]".into());
    };
    let crash = args.next().as_deref() == Some("--crash");
    let options = WriterOptions {
        shard_max_bytes: 16 * 1024,
        chunk_size: 4 * 1024,
    };
    let mut writer = DatasetWriter::create_or_open(&dir, options.clone())?;
    let operators = ["alice", "bob", "alice", "carol", "bob", "alice"];
    for (i, operator) in operators.iter().enumerate() {
        let id = format!("s1-e{i:03}");
        let episode = fixtures::episode(&Spec {
            operator,
            success: i % 3 != 1,
            steps: 6 + i as u32,
            ..Spec::new(&id)
        });
        writer.commit(&episode)?;
    }
    writer.finish()?;

    if crash {
        let mut writer = DatasetWriter::create_or_open(&dir, options)?;
        writer.commit(&fixtures::episode(&Spec {
            operator: "dave",
            embodiment: "pendulum",
            task: "swingup",
            images: false,
            ..Spec::new("s2-e000")
        }))?;
        writer.commit(&fixtures::minimal_episode("s2-e001"))?;
        // Die without finishing: no destructor, no footer.
        std::mem::forget(writer);
        let mut shards: Vec<_> = std::fs::read_dir(&dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        shards.sort();
        if let Some(last) = shards.last() {
            let mut f = std::fs::OpenOptions::new().append(true).open(last)?;
            f.write_all(&[0x06, 0x00, 0x10, 0, 0, 0, 0, 0, 0])?;
            f.write_all(b"half a chunk")?;
        }
    }

    let reader = DatasetReader::open(&dir)?;
    print!("{}", reader.info()?);
    Ok(())
}
