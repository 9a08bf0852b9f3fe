//! The `scve` library: data, training, evaluation and the command line.
