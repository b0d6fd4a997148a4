//! Rotor balance by centre of mass: the loads' Σ mᵢ·rᵢ must be (nearly) zero. With every
//! bucket at the same swing radius R, Σ mᵢ·rᵢ = R·Σ mᵢ·uᵢ, so the imbalance is reported as an
//! equivalent mass at the swing radius, |Σ mᵢ·uᵢ| grams, comparable with a tolerance such as
//! "match tubes to 0.1 g". Pairs are a special case: three equal tubes at 120° balance too.

use nalgebra::Vector2;

use crate::machine::Machine;

/// A tube in a bucket.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Load {
    /// 0-based.
    pub bucket: usize,
    pub mass_g: f64,
}

/// Σ mᵢ·uᵢ over the loads, grams (equivalent mass at the swing radius, as a vector).
pub fn imbalance(m: &Machine, loads: &[Load]) -> Vector2<f64> {
    loads
        .iter()
        .map(|l| m.bucket_dir(l.bucket) * l.mass_g)
        .sum()
}

/// A change that would balance the rotor.
#[derive(Debug, Clone, PartialEq)]
pub enum BalanceFix {
    /// Load this declared tube into this (0-based) bucket.
    LoadTube { tube: String, bucket: usize },
    /// Load a tube holding this much water into this bucket.
    LoadNew { bucket: usize, volume_ul: f64 },
    /// Change the contents of a loaded tube to this volume.
    Fill { tube: String, volume_ul: f64 },
}

/// Finds the change that balances the rotor best, if one brings it within tolerance.
/// `loaded` names the tube in each load; `spare` lists tubes on the bench that could be
/// loaded, with their masses.
pub fn suggest_balance(
    m: &Machine,
    loads: &[Load],
    loaded: &[&str],
    spare: &[(&str, f64)],
) -> Option<BalanceFix> {
    let s = imbalance(m, loads);
    let tol = m.centrifuge.balance_tolerance_g;
    let empty = m.tubes.empty_mass_g;
    let density = m.tubes.density_g_per_ml;
    let capacity = m.centrifuge.bucket_capacity_ul;
    let n = m.centrifuge.buckets as usize;
    let free: Vec<usize> = (0..n)
        .filter(|b| !loads.iter().any(|l| l.bucket == *b))
        .collect();
    let to_volume = |mass: f64| (mass - empty) / density * 1000.0;
    // Candidates by preference: the first kind that balances wins, so labrun suggests a
    // spare tube before a new one, and adding liquid before taking any from a sample.
    let mut spare_fixes = Vec::new();
    for &(tube, mass) in spare {
        for &b in &free {
            let fix = BalanceFix::LoadTube {
                tube: tube.to_owned(),
                bucket: b,
            };
            spare_fixes.push(((s + m.bucket_dir(b) * mass).norm(), fix));
        }
    }
    // A new tube in a free bucket: the least-squares mass along that bucket's direction.
    let mut new_fixes = Vec::new();
    for &b in &free {
        let u = m.bucket_dir(b);
        let mass = -s.dot(&u);
        let volume = to_volume(mass);
        if (0.0..=capacity).contains(&volume) {
            new_fixes.push((
                (s + u * mass).norm(),
                BalanceFix::LoadNew {
                    bucket: b,
                    volume_ul: volume,
                },
            ));
        }
    }
    // More liquid (first) or less liquid in a loaded tube.
    let (mut up, mut down) = (Vec::new(), Vec::new());
    for (l, tube) in loads.iter().zip(loaded) {
        let u = m.bucket_dir(l.bucket);
        let delta = -s.dot(&u);
        let volume = to_volume(l.mass_g + delta);
        if (0.0..=capacity).contains(&volume) {
            let fix = BalanceFix::Fill {
                tube: (*tube).to_owned(),
                volume_ul: volume,
            };
            let list = if delta >= 0.0 { &mut up } else { &mut down };
            list.push(((s + u * delta).norm(), fix));
        }
    }
    [spare_fixes, new_fixes, up, down]
        .into_iter()
        .find_map(|kind| {
            kind.into_iter()
                .filter(|(r, _)| *r <= tol)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, fix)| fix)
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::{builtin, load_machine};

    fn load(bucket: usize, mass_g: f64) -> Load {
        Load { bucket, mass_g }
    }

    fn machine(buckets: u32) -> Machine {
        let mut m = load_machine(builtin("benchtop").unwrap()).unwrap();
        m.centrifuge.buckets = buckets;
        m
    }

    #[test]
    fn an_opposite_pair_of_equal_masses_balances() {
        let m = machine(2);
        let s = imbalance(&m, &[load(0, 1.6), load(1, 1.6)]);
        assert!(s.norm() < 1e-12);
    }

    #[test]
    fn three_equal_tubes_at_120_degrees_balance_without_any_pair() {
        let m = machine(6);
        let loads: Vec<Load> = [0, 2, 4].iter().map(|&b| load(b, 1.5)).collect();
        assert!(imbalance(&m, &loads).norm() < 1e-9);
        // Two of them alone do not.
        assert!((imbalance(&m, &loads[..2]).norm() - 1.5).abs() < 1e-9);
    }

    #[test]
    fn adjacent_pair_is_unbalanced_even_if_masses_match() {
        let m = machine(6);
        let s = imbalance(&m, &[load(0, 1.5), load(1, 1.5)]);
        // |u0 + u1| = 2 cos 30° = √3.
        assert!((s.norm() - 1.5 * 3f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn suggests_a_declared_spare_tube_in_the_opposite_bucket() {
        let m = machine(2);
        let fix = suggest_balance(
            &m,
            &[load(0, 1.6)],
            &["lysate"],
            &[("balance", 1.6), ("other", 1.2)],
        );
        assert_eq!(
            fix,
            Some(BalanceFix::LoadTube {
                tube: "balance".into(),
                bucket: 1
            })
        );
    }

    #[test]
    fn suggests_a_new_tube_of_the_right_volume() {
        let m = machine(2);
        let fix = suggest_balance(&m, &[load(0, 1.6)], &["lysate"], &[]);
        match fix {
            Some(BalanceFix::LoadNew {
                bucket: 1,
                volume_ul,
            }) => assert!((volume_ul - 600.0).abs() < 1e-6),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn suggests_topping_up_the_lighter_tube_when_the_rotor_is_full() {
        let m = machine(2);
        let loads = [load(0, 1.6), load(1, 1.3)];
        // Both topping `balance` up to 600 µL and taking `lysate` down to 300 µL balance it
        // exactly; labrun never suggests taking sample away when adding water works.
        let fix = suggest_balance(&m, &loads, &["lysate", "balance"], &[]);
        match fix {
            Some(BalanceFix::Fill { tube, volume_ul }) => {
                assert_eq!(tube, "balance");
                assert!((volume_ul - 600.0).abs() < 1e-6, "{volume_ul}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn no_single_change_can_balance_two_adjacent_tubes_in_a_six_rotor() {
        let m = machine(6);
        let loads = [load(0, 1.5), load(1, 1.5)];
        // The opposite of their resultant lies between buckets 3 and 4: no one bucket is on it.
        assert_eq!(
            suggest_balance(&m, &loads, &["a", "b"], &[("c", 1.5)]),
            None
        );
    }
}
