//! Conversion of the generated sets into [`lasesom_data::Dataset`] folders.

use crate::bar::BarSet;
use crate::sheet::SheetSet;
use crate::trajectory::TrajectorySet;
use lasesom_core::ShapeKind;
use lasesom_data::{Dataset, Trajectory};
use std::path::PathBuf;

/// Chain or episode ids as `groups.npy` values.
pub fn as_groups(ids: &[usize]) -> Vec<i64> {
    ids.iter().map(|&g| g as i64).collect()
}

impl BarSet {
    /// The bar set as a marker data set (`shapes.npy`, `labels.npy`, `classes.txt`,
    /// `groups.npy` with the chain of each shape), with the trajectories beside it
    /// (`traj_*.npy`) when given.
    pub fn to_dataset(&self, trajectory: Option<&TrajectorySet>) -> Dataset {
        Dataset {
            dir: PathBuf::new(),
            kind: ShapeKind::Markers,
            shapes: self.shapes.clone(),
            labels: Some(self.labels.clone()),
            classes: Some(self.classes.clone()),
            frame_names: None,
            trajectory: trajectory.map(TrajectorySet::to_trajectory),
            groups: Some(as_groups(&self.groups)),
        }
    }
}

impl TrajectorySet {
    /// The observed frames with their labels and episode ids.
    pub fn to_trajectory(&self) -> Trajectory {
        Trajectory {
            shapes: self.shapes.clone(),
            labels: Some(self.labels.clone()),
            episode: Some(self.episode.clone()),
        }
    }

    /// The trajectories alone as a marker data set with a trajectory (the frames are
    /// both the shapes and the trajectory).
    pub fn to_dataset(&self) -> Dataset {
        Dataset {
            dir: PathBuf::new(),
            kind: ShapeKind::Markers,
            shapes: self.shapes.clone(),
            labels: Some(self.labels.clone()),
            classes: Some(self.classes.clone()),
            frame_names: None,
            trajectory: Some(self.to_trajectory()),
            groups: Some(as_groups(&self.episode)),
        }
    }
}

impl SheetSet {
    /// The depth clouds as a cloud data set (`frames/*.npy`, labels, classes,
    /// chain of each frame as groups).
    pub fn to_dataset(&self) -> Dataset {
        Dataset {
            dir: PathBuf::new(),
            kind: ShapeKind::Cloud,
            shapes: self.clouds.clone(),
            labels: Some(self.labels.clone()),
            classes: Some(self.classes.clone()),
            frame_names: None,
            trajectory: None,
            groups: Some(as_groups(&self.groups)),
        }
    }

    /// The clean meshes (all with the same ordered nodes) as a marker-like data set.
    pub fn meshes_dataset(&self) -> Dataset {
        Dataset {
            dir: PathBuf::new(),
            kind: ShapeKind::Markers,
            shapes: self.meshes.clone(),
            labels: Some(self.labels.clone()),
            classes: Some(self.classes.clone()),
            frame_names: None,
            trajectory: None,
            groups: Some(as_groups(&self.groups)),
        }
    }
}
