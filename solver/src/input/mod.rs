//! Input of the pipeline: mesh file formats (readers and the OBJ writer) and validation to one clean, oriented manifold disk.

pub mod formats;
pub mod tube;
pub mod validate;
