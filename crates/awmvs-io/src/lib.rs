//! awmvs-io: file formats and scene layouts.
