//! View selection: the colmap2mvsnet pair score.
