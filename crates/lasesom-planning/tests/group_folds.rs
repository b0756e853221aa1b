//! `stratified_group_folds` against scikit-learn's `StratifiedGroupKFold(shuffle=False)`
//! on the committed fixture written by `scripts/gen_group_folds_fixture.py`.

use lasesom_planning::stratified_group_folds;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/group_folds.npz"
);

fn arr(npz: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, name: &str) -> Vec<i64> {
    npz.by_name(name)
        .unwrap()
        .unwrap_or_else(|| panic!("{name} missing from the fixture"))
        .into_vec()
        .unwrap()
}

#[test]
fn group_folds_equal_sklearn() {
    let mut npz = npyz::npz::NpzArchive::open(FIXTURE).expect("open group_folds.npz");
    for case in ["chains", "mixed", "uneven"] {
        let labels: Vec<usize> = arr(&mut npz, &format!("{case}_labels"))
            .iter()
            .map(|&v| v as usize)
            .collect();
        let groups = arr(&mut npz, &format!("{case}_groups"));
        let want: Vec<usize> = arr(&mut npz, &format!("{case}_folds"))
            .iter()
            .map(|&v| v as usize)
            .collect();
        let splits = arr(&mut npz, &format!("{case}_splits"))[0] as usize;
        let got = stratified_group_folds(&labels, &groups, splits, false, 0).unwrap();
        let differ = got.iter().zip(&want).filter(|(a, b)| a != b).count();
        assert_eq!(
            differ,
            0,
            "{case}: {differ} of {} samples in another fold than sklearn's",
            want.len()
        );
        // no group in two folds
        let mut fold_of = std::collections::HashMap::new();
        for (g, f) in groups.iter().zip(&got) {
            assert_eq!(
                *fold_of.entry(g).or_insert(*f),
                *f,
                "{case}: group {g} split"
            );
        }
    }
}
