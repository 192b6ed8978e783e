use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
const EPS4: f64 = f64::EPSILON * 4.0;
fn mat2euler(m: &[f64; 9]) -> [f64; 3] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let cy = (at(2, 2) * at(2, 2) + at(1, 2) * at(1, 2)).sqrt();
    if cy > EPS4 {
        [-at(1, 2).atan2(at(2, 2)), -(-at(0, 2)).atan2(cy), -at(0, 1).atan2(at(0, 0))]
    } else {
        [0.0, -(-at(0, 2)).atan2(cy), -(-at(1, 0)).atan2(at(1, 1))]
    }
}
fn main() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let mut worst = 0.0f64; let mut worst_t = 0.0f64;
    let mut mats = Vec::new();
    for _ in 0..100000 {
        let q = UnitQuaternion::from_euler_angles(rng.gen_range(-3.1..3.1), rng.gen_range(-1.5..1.5), rng.gen_range(-3.1..3.1));
        let r: Matrix3<f64> = *q.to_rotation_matrix().matrix();
        let mut m = [0.0; 9];
        for i in 0..3 { for j in 0..3 { m[3*i+j] = r[(i,j)]; } }
        mats.push((m, r));
    }
    for (m, r) in &mats {
        let g = mat2euler(m);
        let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(*r).euler_angles();
        let n = [roll, pitch, yaw];
        let d = (0..3).map(|k| (g[k]-n[k]).abs()).fold(0.0, f64::max);
        worst = worst.max(d);
        let (r2, p2, y2) = Rotation3::from_matrix_unchecked(r.transpose()).euler_angles();
        let n2 = [-r2, -p2, -y2];
        worst_t = worst_t.max((0..3).map(|k| (g[k]-n2[k]).abs()).fold(0.0, f64::max));
    }
    println!("max |gym - nalgebra euler_angles(m)| = {worst:e}; vs -(euler_angles(m^T)) = {worst_t:e}");
    // Near gimbal lock: pitch = ±pi/2 exactly and within 1e-9
    for &p in &[std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2 - 1e-9, -std::f64::consts::FRAC_PI_2] {
        let q = UnitQuaternion::from_euler_angles(0.3, p, -0.7);
        let r: Matrix3<f64> = *q.to_rotation_matrix().matrix();
        let mut m = [0.0; 9];
        for i in 0..3 { for j in 0..3 { m[3*i+j] = r[(i,j)]; } }
        let (a,b,c) = Rotation3::from_matrix_unchecked(r).euler_angles();
        let (a2,b2,c2) = Rotation3::from_matrix_unchecked(r.transpose()).euler_angles();
        println!("pitch {p}: gym {:?} nalgebra(m) {:?} -nalgebra(m^T) {:?}", mat2euler(&m), (a,b,c), (-a2,-b2,-c2));
    }
    let t = std::time::Instant::now(); let mut s = 0.0;
    for _ in 0..20 { for (m, _) in &mats { let e = mat2euler(std::hint::black_box(m)); s += e[0]; } }
    let ours = t.elapsed().as_nanos() as f64 / (20.0 * mats.len() as f64);
    let t = std::time::Instant::now();
    for _ in 0..20 { for (_, r) in &mats { let e = Rotation3::from_matrix_unchecked(std::hint::black_box(*r)).euler_angles(); s += e.0; } }
    let theirs = t.elapsed().as_nanos() as f64 / (20.0 * mats.len() as f64);
    println!("ns per call: ours {ours:.1}, nalgebra {theirs:.1} ({s})");
    let _ = Vector3::<f64>::zeros();
}
