//! Where demonstrations are placed.

use rand::SeedableRng;
use rand::rngs::StdRng;
use tabletop::task::{
    Spread, WORKSPACE_CENTRE, WORKSPACE_X, WORKSPACE_Y, demo_placement, stagger_step,
};

#[test]
fn a_lattice_spread_puts_one_demonstration_in_each_cell_of_two_by_four() {
    let mut rng = StdRng::seed_from_u64(5);
    let (x0, y0) = (
        WORKSPACE_CENTRE[0] - WORKSPACE_X / 2.0,
        WORKSPACE_CENTRE[1] - WORKSPACE_Y / 2.0,
    );
    let mut seen = [[0; 2]; 4];
    for k in 0..8 {
        let p = demo_placement(Spread::Lattice, k, 8, &mut rng);
        assert!(p.in_workspace(), "{p:?}");
        let col = ((p.xy.x - x0) / (WORKSPACE_X / 2.0)).floor() as usize;
        let row = ((p.xy.y - y0) / (WORKSPACE_Y / 4.0)).floor() as usize;
        seen[row][col] += 1;
        // In the middle half of its cell: at least a quarter cell from each of its sides.
        let fx = (p.xy.x - x0) / (WORKSPACE_X / 2.0) - col as f64;
        let fy = (p.xy.y - y0) / (WORKSPACE_Y / 4.0) - row as f64;
        assert!(
            (0.25..=0.75).contains(&fx) && (0.25..=0.75).contains(&fy),
            "{fx} {fy}"
        );
    }
    assert_eq!(seen, [[1; 2]; 4]);
}

#[test]
fn a_stagger_spread_gives_every_demonstration_a_strip_of_its_own_along_both_axes() {
    assert_eq!(stagger_step(8), 5);
    assert_eq!(stagger_step(1), 1);
    assert_eq!(stagger_step(10), 7); // 6 is nearer 10/φ but shares a factor with 10
    for n in [1, 2, 5, 8, 12] {
        let mut rng = StdRng::seed_from_u64(n as u64);
        let (x0, y0) = (
            WORKSPACE_CENTRE[0] - WORKSPACE_X / 2.0,
            WORKSPACE_CENTRE[1] - WORKSPACE_Y / 2.0,
        );
        let (mut cols, mut rows) = (vec![0; n], vec![0; n]);
        for k in 0..n {
            let p = demo_placement(Spread::Stagger, k, n, &mut rng);
            assert!(p.in_workspace(), "{p:?}");
            let fx = (p.xy.x - x0) / (WORKSPACE_X / n as f64);
            let fy = (p.xy.y - y0) / (WORKSPACE_Y / n as f64);
            let (col, row) = (fx.floor() as usize, fy.floor() as usize);
            assert_eq!(row, k, "demonstration {k} of {n} in its own y strip");
            assert!(
                (0.25..=0.75).contains(&(fx - col as f64))
                    && (0.25..=0.75).contains(&(fy - row as f64)),
                "{fx} {fy}"
            );
            cols[col] += 1;
            rows[row] += 1;
        }
        assert_eq!(cols, vec![1; n], "every x strip once for n = {n}");
        assert_eq!(rows, vec![1; n]);
    }
}

#[test]
fn spreads_parse_from_their_names_and_random_stays_in_the_workspace() {
    for s in Spread::ALL {
        assert_eq!(Spread::from_name(s.name()), Some(s));
    }
    assert_eq!(Spread::from_name("grid"), None);
    let mut rng = StdRng::seed_from_u64(1);
    for k in 0..50 {
        assert!(demo_placement(Spread::Random, k, 8, &mut rng).in_workspace());
    }
}
