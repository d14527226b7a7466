//! The preview of augmented clips draws every clip and every person.

use potr3d_augment::{AugmentConfig, Generator, Sequence};
use potr3d_core::synthetic::walker_pose;

/// Walkers in world coordinates (Y up), as in the augmentation's own property tests.
fn motions() -> Vec<Sequence> {
    (0..4)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..60)
                .map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 0.8 + 0.2 * i as f32, i as f32).map(|q| [q[0], -q[1], -q[2]]))
                .collect(),
        })
        .collect()
}

fn generator(cfg: AugmentConfig, seed: u64) -> Generator {
    Generator::new(cfg, motions(), seed).unwrap()
}

#[test]
fn the_preview_draws_every_clip() {
    let clips = generator(AugmentConfig { persons_min: 2, ..AugmentConfig::default() }, 5).clips(0, 3, 1).unwrap();
    let canvas = potr3d_render::clips::render(&clips);
    assert_eq!(canvas.height, 3 * (420 + 12) + 12);
    // Each person's colour appears on the picture.
    for n in 0..clips[0].persons {
        let colour = potr3d_render::canvas::person_colour(n as i64 + 1);
        assert!(canvas.pixels.contains(&colour), "person {n} not drawn");
    }
    if let Ok(path) = std::env::var("POTR3D_PREVIEW_OUT") {
        std::fs::write(path, canvas.to_png()).unwrap();
    }
}
