//! The typed errors of the pipeline. Options are named by [`OptionField`]s inside a [`Message`],
//! never by a front end's spelling of them: the `seg3d` command shows each as its flag, another
//! front end (a server, a config file) as its own name.

use std::fmt;
use std::path::PathBuf;

use seg3d_core::CoreError;
use seg3d_io::IoError;
use seg3d_lift::LiftError;
use seg3d_model::ModelError;
use seg3d_synth::SynthError;
use seg3d_viewer::ViewerError;

/// An option of the pipeline that a message can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OptionField {
    /// A TUM associations file that pairs colour and depth frames.
    Associations,
    /// The backend: flex, ndarray or wgpu.
    Backend,
    /// A list of class names.
    Classes,
    /// How many scenes to generate.
    Count,
    /// The GPU a wgpu backend runs on.
    Device,
    /// A fixed camera-to-robot extrinsics file.
    Extrinsics,
    /// Permission to write into an existing output folder.
    Force,
    /// Skipping the units of a sharded run that are done, redoing partial ones.
    Resume,
    /// Frames per synthetic sequence.
    Frames,
    /// [`ModelOptions::max_detections`](crate::ModelOptions::max_detections).
    MaxDetections,
    /// [`ModelOptions::max_size`](crate::ModelOptions::max_size).
    MaxSize,
    /// The largest time between a frame and its pose, seconds.
    MaxTimeDifferenceS,
    /// [`ModelOptions::min_size`](crate::ModelOptions::min_size).
    MinSize,
    /// A synthetic sequence with one object behind occluders in every frame.
    Occluded,
    /// The output folder.
    Out,
    /// A camera trajectory file.
    Poses,
    /// Drift of a synthetic sequence's written poses per frame (metres, degrees).
    PoseDrift,
    /// Noise of a synthetic sequence's written poses (metres, degrees).
    PoseNoise,
    /// [`ModelOptions::score_thresh`](crate::ModelOptions::score_thresh).
    ScoreThresh,
    /// The camera path of a synthetic sequence (orbit, handheld).
    Sequence,
    /// A list of sequence folders, or a folder of them.
    Sequences,
    /// How many shards a run is split into.
    ShardCount,
    /// Which shard of a run this process does, from 0.
    ShardIndex,
    /// [`ModelOptions::subdivision_steps`](crate::ModelOptions::subdivision_steps).
    SubdivisionSteps,
    /// A weights file.
    Weights,
}

impl OptionField {
    /// The field's name in the library (`score_thresh`).
    pub fn name(self) -> &'static str {
        match self {
            OptionField::Associations => "associations",
            OptionField::Backend => "backend",
            OptionField::Classes => "classes",
            OptionField::Count => "count",
            OptionField::Device => "device",
            OptionField::Extrinsics => "extrinsics",
            OptionField::Force => "force",
            OptionField::Resume => "resume",
            OptionField::Frames => "frames",
            OptionField::MaxDetections => "max_detections",
            OptionField::MaxSize => "max_size",
            OptionField::MaxTimeDifferenceS => "max_time_difference_s",
            OptionField::MinSize => "min_size",
            OptionField::Occluded => "occluded",
            OptionField::Out => "out",
            OptionField::Poses => "poses",
            OptionField::PoseDrift => "pose_drift",
            OptionField::PoseNoise => "pose_noise",
            OptionField::ScoreThresh => "score_thresh",
            OptionField::Sequence => "sequence",
            OptionField::Sequences => "sequences",
            OptionField::ShardCount => "shard_count",
            OptionField::ShardIndex => "shard_index",
            OptionField::SubdivisionSteps => "subdivision_steps",
            OptionField::Weights => "weights",
        }
    }
}

/// One piece of a [`Message`].
#[derive(Clone, Debug, PartialEq)]
pub enum Piece {
    /// Plain text.
    Text(String),
    /// An option, shown in the reader's spelling.
    Field(OptionField),
}

impl From<OptionField> for Piece {
    fn from(f: OptionField) -> Piece {
        Piece::Field(f)
    }
}

impl From<String> for Piece {
    fn from(s: String) -> Piece {
        Piece::Text(s)
    }
}

impl From<&str> for Piece {
    fn from(s: &str) -> Piece {
        Piece::Text(s.to_string())
    }
}

/// A message that may name options: text and [`OptionField`]s. Its `Display` writes a field as
/// its library name in backticks (`` `score_thresh` ``); [`Message::render`] writes it as the
/// caller spells it.
#[derive(Clone, Debug, PartialEq)]
pub struct Message(pub Vec<Piece>);

impl Message {
    /// The text, each field written by `spell`.
    pub fn render(&self, spell: impl Fn(OptionField) -> String) -> String {
        self.0
            .iter()
            .map(|p| match p {
                Piece::Text(t) => t.clone(),
                Piece::Field(f) => spell(*f),
            })
            .collect()
    }

    /// The options the message names, in order.
    pub fn fields(&self) -> impl Iterator<Item = OptionField> + '_ {
        self.0.iter().filter_map(|p| match p {
            Piece::Field(f) => Some(*f),
            Piece::Text(_) => None,
        })
    }
}

impl fmt::Display for Message {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render(|field| format!("`{}`", field.name())))
    }
}

impl From<String> for Message {
    fn from(s: String) -> Message {
        Message(vec![Piece::Text(s)])
    }
}

impl From<&str> for Message {
    fn from(s: &str) -> Message {
        Message(vec![Piece::from(s)])
    }
}

/// A [`Message`] of pieces: text (`&str`, `String`) and [`OptionField`]s, in order.
#[macro_export]
macro_rules! message {
    ($($piece:expr),* $(,)?) => {
        $crate::error::Message(vec![$($crate::error::Piece::from($piece)),*])
    };
}

/// Everything that can go wrong in seg3d; each message names the thing at fault and the fix.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An option value that is out of range or inconsistent with another.
    #[error("{0}")]
    InvalidOption(Message),
    /// An input file that is missing, unreadable or inconsistent with the others.
    #[error("{0}")]
    Input(Message),
    /// The output folder exists and replacing seg3d's files in it was not asked for
    /// ([`OptionField::Force`]).
    #[error("output folder {0} already exists; ask to write into it (`force`), or choose another output folder")]
    OutputExists(PathBuf),
    /// An output file exists and replacing it was not asked for ([`OptionField::Force`]).
    #[error("{0} already exists; ask to replace it (`force`), or choose another output folder")]
    FileExists(PathBuf),
    /// The backend could not start.
    #[error("{0}")]
    Backend(Message),
    /// The model failed to load or run.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An input is not what its type promises, or two inputs do not cover the same pixels.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// Lifting failed.
    #[error(transparent)]
    Lift(#[from] LiftError),
    /// The object map refused an option or a frame.
    #[error(transparent)]
    Map(#[from] seg3d_map::MapError),
    /// Reading an input file or writing an output file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Writing the viewer page failed.
    #[error(transparent)]
    Viewer(#[from] ViewerError),
    /// Generating or writing a synthetic scene failed.
    #[error(transparent)]
    Synth(#[from] SynthError),
    /// Writing an output failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl Error {
    /// An [`Error::InvalidOption`].
    pub fn invalid_option(m: impl Into<Message>) -> Error {
        Error::InvalidOption(m.into())
    }

    /// An [`Error::Input`].
    pub fn input(m: impl Into<Message>) -> Error {
        Error::Input(m.into())
    }

    /// An [`Error::Backend`].
    pub fn backend(m: impl Into<Message>) -> Error {
        Error::Backend(m.into())
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_names_fields_in_the_readers_spelling() {
        let m = message![OptionField::MaxSize, " 10 is below 32; give ", OptionField::MinSize, " too"];
        assert_eq!(m.to_string(), "`max_size` 10 is below 32; give `min_size` too");
        let flags = m.render(|f| format!("--{}", f.name().replace('_', "-")));
        assert_eq!(flags, "--max-size 10 is below 32; give --min-size too");
        assert_eq!(m.fields().collect::<Vec<_>>(), [OptionField::MaxSize, OptionField::MinSize]);
    }
}
