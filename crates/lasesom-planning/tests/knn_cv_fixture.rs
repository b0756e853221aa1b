//! Cross-validation against scikit-learn's fold scores on the anchors' fixture.

use lasesom_core::Mat;
use lasesom_planning::{cross_validate, stratified_folds, KnnClassifier, KnnIndex};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/anchors/knn_cv_fixture.npz"
);

fn load() -> (Mat, Vec<usize>, Vec<usize>, Vec<f64>) {
    let mut npz = npyz::npz::NpzArchive::open(FIXTURE).expect("open knn_cv_fixture.npz");
    let x = npz.by_name("X").unwrap().expect("X");
    let shape = x.shape().to_vec();
    let x: Vec<f64> = x.into_vec().unwrap();
    let y: Vec<i64> = npz.by_name("y").unwrap().expect("y").into_vec().unwrap();
    let fold: Vec<i64> = npz
        .by_name("fold")
        .unwrap()
        .expect("fold")
        .into_vec()
        .unwrap();
    let scores: Vec<f64> = npz
        .by_name("fold_scores")
        .unwrap()
        .expect("fold_scores")
        .into_vec()
        .unwrap();
    let m = Mat::new(shape[0] as usize, shape[1] as usize, x).unwrap();
    (
        m,
        y.iter().map(|&v| v as usize).collect(),
        fold.iter().map(|&v| v as usize).collect(),
        scores,
    )
}

#[test]
fn fold_scores_equal_sklearn() {
    let (x, y, fold, scores) = load();
    assert_eq!((x.rows, x.cols), (8248, 4));
    let rep = cross_validate(&x, &y, &fold, &[12]).unwrap();
    assert_eq!(
        rep.fold_scores[0], scores,
        "per-fold accuracy must equal sklearn's"
    );
    // our unshuffled stratified folds are sklearn's StratifiedKFold(5) folds
    let ours = stratified_folds(&y, 5, false, 0).unwrap();
    assert!(
        ours == fold,
        "stratified_folds differs from sklearn's StratifiedKFold(5)"
    );
    let rep = cross_validate(&x, &y, &ours, &[1, 12, 30]).unwrap();
    assert_eq!(rep.fold_scores[1], scores);
}

#[test]
fn classifier_matches_a_linear_scan_vote() {
    let (x, y, fold, _) = load();
    // train on folds 1..4, predict fold 0 with an obvious linear-scan kNN vote
    let tr: Vec<usize> = (0..x.rows).filter(|&i| fold[i] != 0).collect();
    let te: Vec<usize> = (0..x.rows).filter(|&i| fold[i] == 0).take(300).collect();
    let pick =
        |ids: &[usize]| Mat::from_rows(&ids.iter().map(|&i| x.row(i).to_vec()).collect::<Vec<_>>());
    let (xtr, xte) = (pick(&tr), pick(&te));
    let ytr: Vec<usize> = tr.iter().map(|&i| y[i]).collect();
    let clf = KnnClassifier::fit(&xtr, &ytr, 12).unwrap();
    let got = clf.predict(&xte).unwrap();
    for (r, &g) in got.iter().enumerate() {
        let q = xte.row(r);
        let mut d: Vec<(f64, usize)> = (0..xtr.rows)
            .map(|j| {
                (
                    xtr.row(j)
                        .iter()
                        .zip(q)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>(),
                    j,
                )
            })
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut counts = [0usize; 7];
        d[..12].iter().for_each(|&(_, j)| counts[ytr[j]] += 1);
        let best = (0..7).fold(0, |b, c| if counts[c] > counts[b] { c } else { b });
        assert_eq!(g, best, "query {r}");
    }
    assert_eq!(KnnIndex::new(&xtr).unwrap().len(), tr.len());
}
