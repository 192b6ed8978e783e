//! Offscreen rendering with no display: frames have the requested size, are not blank, and
//! change when the scene moves.

use mujoco::{Camera, Renderer, Simulation};

const MODEL: &str = r#"<mujoco>
  <worldbody>
    <light pos="0 0 3"/>
    <geom type="plane" size="2 2 0.1" rgba="0.3 0.3 0.3 1"/>
    <body name="box" pos="0 0 0.5">
      <freejoint/>
      <geom type="box" size="0.2 0.2 0.2" rgba="0.9 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>"#;

fn spread(frame: &[u8]) -> f64 {
    let n = frame.len() as f64;
    let mean = frame.iter().map(|&b| b as f64).sum::<f64>() / n;
    (frame
        .iter()
        .map(|&b| (b as f64 - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

#[test]
fn frames_are_sized_not_blank_and_follow_the_state() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("box.xml");
    std::fs::write(&path, MODEL).unwrap();
    let mut sim = Simulation::from_xml(&path).unwrap();
    sim.forward();
    let mut r = Renderer::new(&mut sim, 160, 120).expect("an EGL context (Mesa)");
    let camera = Camera {
        distance: 3.0,
        azimuth: 90.0,
        elevation: -20.0,
        lookat: [0.0, 0.0, 0.3],
    };
    let first = r.render(&sim, &camera).to_vec();
    assert_eq!(first.len(), 160 * 120 * 3);
    assert!(spread(&first) > 5.0, "a frame with content, not one colour");
    // The box falls onto the plane: the picture changes.
    for _ in 0..200 {
        sim.step();
    }
    let second = r.render(&sim, &camera).to_vec();
    let changed = first.iter().zip(&second).filter(|(a, b)| a != b).count();
    assert!(changed > 100, "only {changed} bytes changed");
    // Red dominates somewhere: the box is drawn with its colour.
    let reddish = second
        .chunks_exact(3)
        .filter(|p| p[0] > 2 * p[1].max(1) && p[0] > 80)
        .count();
    assert!(reddish > 50, "{reddish} red pixels");
    assert!(Renderer::new(&mut sim, 0, 10).is_err());
}
