//! CSV files that grow during a run (history, fracture log, fragments): `NAME.partial` until
//! the run ends, renamed to `NAME` only then, every row flushed as it is made, and cut back to
//! a checkpoint's length on resume.

use std::io::Write;
use std::path::PathBuf;

pub struct PartialCsv {
    pub dir: PathBuf,
    name: &'static str,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl PartialCsv {
    pub fn new(dir: PathBuf, name: &'static str) -> Self {
        Self { dir, name, file: None }
    }

    pub fn partial_path(&self) -> PathBuf {
        self.dir.join(format!("{}.partial", self.name))
    }

    pub fn final_path(&self) -> PathBuf {
        self.dir.join(self.name)
    }

    /// Appends `rows` (whole lines, each ending in a newline), writing `header()` first when
    /// the file is new.
    pub fn append(&mut self, header: impl FnOnce() -> String, rows: &str) -> std::io::Result<()> {
        if self.file.is_none() {
            // Whichever writer of the run comes first makes the folder (a library user may
            // give one that does not exist yet), as the frame writer does.
            std::fs::create_dir_all(&self.dir)?;
            let mut file = std::io::BufWriter::new(std::fs::File::create(self.partial_path())?);
            writeln!(file, "{}", header())?;
            self.file = Some(file);
        }
        let file = self.file.as_mut().expect("opened above");
        file.write_all(rows.as_bytes())?;
        // Rows reach the disk as they are made, so a killed run keeps its file so far.
        file.flush()
    }

    /// Bytes written so far (all of it is flushed after every append).
    pub fn written_bytes(&self) -> u64 {
        std::fs::metadata(self.partial_path()).map_or(0, |m| m.len())
    }

    /// Continues a resumed run: the partial file is cut back to what the checkpoint had
    /// written and appended to from there. A file the checkpoint had not started yet is
    /// removed and started afresh by the next append.
    pub fn resume_at(&mut self, bytes: u64) -> std::io::Result<()> {
        self.file = None;
        if bytes == 0 {
            return match std::fs::remove_file(self.partial_path()) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
                _ => Ok(()),
            };
        }
        let file = std::fs::OpenOptions::new().write(true).open(self.partial_path())?;
        file.set_len(bytes)?;
        drop(file);
        let file = std::fs::OpenOptions::new().append(true).open(self.partial_path())?;
        self.file = Some(std::io::BufWriter::new(file));
        Ok(())
    }

    /// Replaces the partial file's whole text by `transform` of it (through a temporary file
    /// and a rename), then goes on appending: for a file whose columns grow during the run.
    pub fn rewrite(&mut self, transform: impl FnOnce(&str) -> String) -> std::io::Result<()> {
        if let Some(mut file) = self.file.take() {
            file.flush()?;
        }
        let text = std::fs::read_to_string(self.partial_path())?;
        crate::atomic::write_atomically(&self.partial_path(), transform(&text).as_bytes())?;
        let file = std::fs::OpenOptions::new().append(true).open(self.partial_path())?;
        self.file = Some(std::io::BufWriter::new(file));
        Ok(())
    }

    /// Closes the partial file and gives it its final name.
    pub fn finish(&mut self) -> std::io::Result<()> {
        if let Some(mut file) = self.file.take() {
            file.flush()?;
            drop(file);
            std::fs::rename(self.partial_path(), self.final_path())?;
        }
        Ok(())
    }
}

/// Saves a writer's length in checkpoints under `part` and cuts its file back on load; an
/// error on load stops the run through `OutputErrors`.
pub fn register_checkpoint<R>(world: &mut bevy_ecs::world::World, part: &str)
where
    R: bevy_ecs::resource::Resource
        + bevy_ecs::component::Component<Mutability = bevy_ecs::component::Mutable>
        + std::ops::DerefMut<Target = PartialCsv>,
{
    crate::checkpoint::register::<u64>(
        world,
        part,
        |w| w.resource::<R>().written_bytes(),
        |w, bytes| {
            let mut writer = w.resource_mut::<R>();
            if let Err(e) = writer.resume_at(bytes) {
                let message = format!("resuming {}: {e}", writer.partial_path().display());
                w.resource_mut::<super::OutputErrors>().0.push(message);
            }
        },
    );
}

/// A resource that owns one `PartialCsv` of a fixed name (each file is its own resource, so
/// plugins add and find them independently).
macro_rules! partial_csv_resource {
    ($(#[$doc:meta])* $type:ident, $file:literal) => {
        $(#[$doc])*
        #[derive(bevy_ecs::resource::Resource)]
        pub struct $type(pub $crate::output::csv::PartialCsv);

        impl $type {
            pub fn new(dir: std::path::PathBuf) -> Self {
                Self($crate::output::csv::PartialCsv::new(dir, $file))
            }
        }

        impl std::ops::Deref for $type {
            type Target = $crate::output::csv::PartialCsv;
            fn deref(&self) -> &Self::Target {
                &self.0
            }
        }

        impl std::ops::DerefMut for $type {
            fn deref_mut(&mut self) -> &mut Self::Target {
                &mut self.0
            }
        }
    };
}
pub(crate) use partial_csv_resource;
