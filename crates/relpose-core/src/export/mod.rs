//! Writers of relpose's estimates in other tools' formats.

pub mod colmap;
pub mod colmap_database;
