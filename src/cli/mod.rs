//! The subcommands of `seg3d`, one module each, with the flag groups they share ([`flags`]),
//! the loop of `run` and `detect` over a set ([`batch`]), its two stages overlapped
//! ([`pipelined`]: the next frame read and detected while one is lifted and written),
//! the one output step of every subcommand that writes a frame ([`output`]), the progress bar
//! of sequences ([`progress`]) and the mapping of library errors to one line that names the
//! flags ([`errors`]); the shard a process is and the flags of a resumable run ([`shards`]),
//! `run` and `map` by units ([`run_units`], [`map_units`]) and the merge of a sharded run's manifests ([`merge`]).

pub mod batch;
pub mod demo;
pub mod detect;
pub mod errors;
pub mod eval;
pub mod exit_codes;
pub mod flags;
pub mod inspect;
pub mod lift;
pub mod map;
pub mod map_units;
pub mod merge;
pub mod output;
pub mod pipelined;
pub mod progress;
pub mod run;
pub mod run_units;
pub mod serve;
pub mod shards;
pub mod synth;
pub mod table;
