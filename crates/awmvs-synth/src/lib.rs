//! awmvs-synth: procedural scenes.
