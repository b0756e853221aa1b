//! Bad input gives a clear error, never a panic.

use lasesom_core::Mat;
use lasesom_nn::{
    anchor_pointnet_decoder, mlp_from_torch_npz, read_npz_array, Layer, Mlp, MlpDecoder,
    MlpEncoder, NnError, PointNetEncoder, TorchModule,
};

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

fn msg<T: std::fmt::Debug>(r: Result<T, NnError>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn layer_constructors_validate() {
    assert!(
        msg(Layer::linear_from_vec(2, 3, vec![0.0; 5], vec![0.0; 2]))
            .contains("expected out × in = 2 × 3 = 6")
    );
    assert!(msg(Layer::linear(Mat::zeros(2, 3), vec![0.0; 3]))
        .contains("bias has length 3, expected out = 2"));
    assert!(msg(Layer::linear(
        Mat::new(1, 1, vec![f64::NAN]).unwrap(),
        vec![0.0]
    ))
    .contains("weights[0] is not finite"));
    assert!(msg(Layer::linear(Mat::zeros(0, 3), vec![])).contains("both sizes must be positive"));
    let v = vec![1.0; 3];
    assert!(msg(Layer::batch_norm(
        v.clone(),
        v.clone(),
        v.clone(),
        vec![1.0; 2],
        1e-5
    ))
    .contains("running_var has length 2"));
    assert!(msg(Layer::batch_norm(
        v.clone(),
        v.clone(),
        v.clone(),
        v.clone(),
        0.0
    ))
    .contains("eps must be positive"));
    assert!(msg(Layer::batch_norm(
        v.clone(),
        v.clone(),
        v.clone(),
        vec![-1.0; 3],
        1e-5
    ))
    .contains("running_var[0] + eps"));
    assert!(Layer::linear_from_f32(1, 2, &[1.0, 2.0], &[0.5]).is_ok());
    assert!(
        msg(Layer::linear_from_in_out_f32(2, 3, &[0.0; 5], &[0.0; 3])).contains("in × out = 2 × 3")
    );
    // burn layout [in, out] is transposed to [out, in]
    let l =
        Layer::linear_from_in_out_f32(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[0.0; 3]).unwrap();
    let Layer::Linear { w, .. } = l else {
        panic!("not linear")
    };
    assert_eq!(
        (w.rows, w.cols, w.data),
        (3, 2, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0])
    );
}

#[test]
fn mlp_checks_widths_and_names_the_layer() {
    let l1 = Layer::linear(Mat::zeros(4, 3), vec![0.0; 4]).unwrap();
    let l2 = Layer::linear(Mat::zeros(2, 5), vec![0.0; 2]).unwrap();
    let e = msg(Mlp::new(3, vec![l1.clone(), Layer::Relu, l2]));
    assert!(
        e.contains("layer 2 (Linear)")
            && e.contains("expects input width 5, but the previous layer outputs 4"),
        "{e}"
    );
    let e = msg(Mlp::new(2, vec![l1.clone()]));
    assert!(e.contains("layer 0 (Linear)"), "{e}");
    assert!(msg(Mlp::new(0, vec![])).contains("input_dim must be positive"));
    assert!(msg(Mlp::from_layers(vec![Layer::Relu])).contains("cannot infer the input width"));
    // fields are public: a hand-built inconsistent layer is caught by Mlp::new
    let bad = Layer::LeakyRelu(f64::INFINITY);
    assert!(msg(Mlp::new(3, vec![bad])).contains("slope must be finite"));
    let mlp = Mlp::new(3, vec![l1]).unwrap();
    assert!(msg(mlp.check_input(&Mat::zeros(2, 2))).contains("expected 3, got 2"));
}

#[test]
fn affine_maps_are_checked() {
    let mlp = Mlp::new(
        3,
        vec![Layer::linear(Mat::zeros(6, 3), vec![0.0; 6]).unwrap()],
    )
    .unwrap();
    let e = msg(MlpDecoder::new(
        mlp.clone(),
        Some((vec![1.0; 5], vec![0.0; 6])),
    ));
    assert!(
        e.contains("output affine map: scale has length 5, expected 6"),
        "{e}"
    );
    let e = msg(MlpDecoder::new(
        mlp.clone(),
        Some((vec![1.0; 6], vec![f64::NAN; 6])),
    ));
    assert!(e.contains("offset[0] is not finite"), "{e}");
    assert!(msg(MlpEncoder::new(
        Mlp::new(4, vec![Layer::Relu]).unwrap(),
        None
    ))
    .contains("not a multiple of 3"));
    assert!(msg(MlpEncoder::new(
        mlp.clone(),
        Some((vec![1.0; 2], vec![0.0; 2]))
    ))
    .contains("input affine map"));
    assert!(msg(PointNetEncoder::new(
        Mlp::new(4, vec![Layer::Relu]).unwrap(),
        8,
        None
    ))
    .contains("must take 3 inputs"));
    assert!(msg(PointNetEncoder::new(mlp, 0, None)).contains("cloud size must be positive"));
}

#[test]
fn npz_loader_errors_name_the_file_and_the_problem() {
    let e = msg(anchor_pointnet_decoder(
        "/nonexistent/dir/pointnet_decoder.npz",
    ));
    assert!(e.contains("/nonexistent/dir/pointnet_decoder.npz"), "{e}");
    // marker file read with the PointNet layout: missing key, listing what is there
    let marker = format!("{FIX}marker_decoder.npz");
    let e = msg(anchor_pointnet_decoder(&marker));
    assert!(
        e.contains("marker_decoder.npz")
            && e.contains("missing array 'net.0.weight'")
            && e.contains("0.weight"),
        "{e}"
    );
    // a BatchNorm where the file has a Linear: shape mismatch
    let e = msg(mlp_from_torch_npz(
        &marker,
        "",
        &[TorchModule::BatchNorm1d { eps: 1e-5 }],
    ));
    assert!(
        e.contains("array '0.weight' has shape [8, 4], expected a vector"),
        "{e}"
    );
    // widths that do not chain (the marker file's module 3 is 8 → 24; skip module 1's width change)
    let e = msg(mlp_from_torch_npz(
        &marker,
        "",
        &[TorchModule::Linear, TorchModule::Linear],
    ));
    assert!(
        e.contains("missing array '1.bias'") || e.contains("1.weight"),
        "{e}"
    );
    // not a zip at all
    let e = msg(anchor_pointnet_decoder(format!("{FIX}fps_cloud.npy")));
    assert!(e.contains("fps_cloud.npy"), "{e}");
    let e = msg(read_npz_array(format!("{FIX}jacobian_fixture.npz"), "nope"));
    assert!(
        e.contains("missing array 'nope'") && e.contains("J0"),
        "{e}"
    );
}

/// Writes a small PointNet-encoder-like state_dict (Conv1d weights `[out, in, 1]`,
/// float64) plus an integer array, to check the loader's general path.
fn write_conv_npz(path: &std::path::Path) {
    use npyz::WriterBuilder;
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    let mut put = |name: &str, shape: &[u64], vals: Vec<f64>| {
        let mut w = npz
            .array::<f64>(name, Default::default())
            .unwrap()
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .unwrap();
        w.extend(vals).unwrap();
        w.finish().unwrap();
    };
    put(
        "net.0.weight",
        &[4, 3, 1],
        (0..12).map(|i| (i as f64 - 6.0) / 5.0).collect(),
    );
    put("net.0.bias", &[4], vec![0.1, -0.2, 0.3, 0.0]);
    put("net.1.weight", &[4], vec![1.0, 2.0, 0.5, 1.5]);
    put("net.1.bias", &[4], vec![0.0, 0.1, -0.1, 0.2]);
    put("net.1.running_mean", &[4], vec![0.05, -0.05, 0.1, 0.0]);
    put("net.1.running_var", &[4], vec![1.0, 0.5, 2.0, 0.25]);
    put(
        "net.3.weight",
        &[2, 4, 1],
        vec![0.3, -0.1, 0.2, 0.5, -0.4, 0.6, 0.1, -0.2],
    );
    put("net.3.bias", &[2], vec![0.01, -0.02]);
    let mut w = npz
        .array::<i64>("count", Default::default())
        .unwrap()
        .default_dtype()
        .shape(&[1])
        .begin_nd()
        .unwrap();
    w.extend([3i64]).unwrap();
    w.finish().unwrap();
}

#[test]
fn conv1d_state_dict_loads_as_per_point_linear() {
    use lasesom_core::Encoder;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pn_encoder.npz");
    write_conv_npz(&path);
    use TorchModule::*;
    let mods = [
        Linear,
        BatchNorm1d { eps: 1e-5 },
        Pointwise(Layer::Relu),
        Linear,
    ];
    let mlp = mlp_from_torch_npz(&path, "net.", &mods).unwrap();
    assert_eq!((mlp.input_dim(), mlp.output_dim()), (3, 2));
    let enc = PointNetEncoder::new(mlp, 2, None).unwrap();
    let cloud = vec![[0.5, -1.0, 2.0], [1.0, 0.0, -0.5]];
    let code = enc.encode(std::slice::from_ref(&cloud)).unwrap();
    // by hand, torch semantics
    let w0: Vec<f64> = (0..12).map(|i| (i as f64 - 6.0) / 5.0).collect();
    let (b0, g, be) = (
        [0.1, -0.2, 0.3, 0.0],
        [1.0, 2.0, 0.5, 1.5],
        [0.0, 0.1, -0.1, 0.2],
    );
    let (mu, var) = ([0.05, -0.05, 0.1, 0.0], [1.0, 0.5, 2.0, 0.25]);
    let w3 = [0.3, -0.1, 0.2, 0.5, -0.4, 0.6, 0.1, -0.2];
    let feat = |p: &[f64; 3]| -> Vec<f64> {
        let h: Vec<f64> = (0..4)
            .map(|o| {
                let x = b0[o] + (0..3).map(|i| w0[o * 3 + i] * p[i]).sum::<f64>();
                (g[o] * (x - mu[o]) / (var[o] + 1e-5f64).sqrt() + be[o]).max(0.0)
            })
            .collect();
        (0..2)
            .map(|o| [0.01, -0.02][o] + (0..4).map(|i| w3[o * 4 + i] * h[i]).sum::<f64>())
            .collect()
    };
    let (f0, f1) = (feat(&cloud[0]), feat(&cloud[1]));
    for c in 0..2 {
        assert!((code.get(0, c) - f0[c].max(f1[c])).abs() < 1e-14);
    }
    let e = msg(read_npz_array(&path, "count"));
    assert!(
        e.contains("pn_encoder.npz") && e.contains("expected float32 or float64"),
        "{e}"
    );
}
