//! Terrain: the ground geometry and an analytic height query `height(x, y)` (world frame, m)
//! that sensors and tasks use instead of ray casts.
//!
//! [`Terrain`] is the serializable description (part of [`super::SimConfig`]);
//! [`Terrain::build`] turns it into a [`TerrainMap`], the generated geometry that a
//! [`super::QuadrupedSim`] holds: its colliders and its height query.

use crate::error::Result;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// The ground the robot stands on (a description; [`Terrain::build`] generates it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Terrain {
    /// An infinite plane at height `z`, m (a half-space collider in the simulator).
    Flat {
        /// Ground height, m.
        z: f32,
    },
}

impl Default for Terrain {
    fn default() -> Self {
        Terrain::Flat { z: 0.0 }
    }
}

impl Terrain {
    /// Generates the geometry; a description that cannot be built is an error naming the field.
    pub fn build(&self) -> Result<TerrainMap> {
        Ok(TerrainMap { desc: self.clone() })
    }
}

/// Generated terrain: colliders and the exact surface height.
#[derive(Clone, Debug)]
pub struct TerrainMap {
    desc: Terrain,
}

impl TerrainMap {
    /// The description this map was built from.
    pub fn description(&self) -> &Terrain {
        &self.desc
    }

    /// Ground height under world point `(x, y)`, m.
    pub fn height(&self, _x: f32, _y: f32) -> f32 {
        match &self.desc {
            Terrain::Flat { z } => *z,
        }
    }

    /// Colliders (no parent body: fixed in the world) that realise this terrain. The top
    /// surface of every collider is the surface that [`TerrainMap::height`] describes.
    pub fn colliders(&self) -> Vec<ColliderBuilder> {
        match &self.desc {
            // a half-space: contacts against it are analytic (no polygonal feature maps)
            Terrain::Flat { z } => {
                vec![ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z)).translation(Vector::new(0.0, 0.0, *z))]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_height_is_constant() {
        let t = Terrain::Flat { z: 0.1 }.build().unwrap();
        assert_eq!(t.height(3.0, -7.0), 0.1);
        assert_eq!(t.colliders().len(), 1);
    }
}
