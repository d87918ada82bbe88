//! Terrain: the ground geometry and an analytic height query `height(x, y)` (world frame, m)
//! that sensors and tasks use instead of ray casts. Flat only for now.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// The ground the robot stands on.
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
    /// Ground height under world point `(x, y)`, m.
    pub fn height(&self, _x: f32, _y: f32) -> f32 {
        match self {
            Terrain::Flat { z } => *z,
        }
    }

    /// Colliders (no parent body: fixed in the world) that realise this terrain. The top
    /// surface of every collider is the surface that [`Terrain::height`] describes.
    pub fn colliders(&self) -> Vec<ColliderBuilder> {
        match self {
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
        let t = Terrain::Flat { z: 0.1 };
        assert_eq!(t.height(3.0, -7.0), 0.1);
        assert_eq!(t.colliders().len(), 1);
    }
}
