//! Bad input gets a typed error naming the buffer or field, never a panic.

use seg3d_kernels::{
    Algorithm, ConvSpec, ConvTransposeSpec, Epilogue, Isa, KernelError, PackOptions, PackedConv2d,
    PackedConvTranspose2d,
};

fn spec3x3() -> ConvSpec {
    ConvSpec { in_channels: 4, out_channels: 5, kernel: 3, stride: 1, padding: 1 }
}

#[test]
fn packing_rejects_wrong_weight_and_bias_lengths() {
    let err = PackedConv2d::new(&[0.0; 179], &[0.0; 5], spec3x3()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "weight", got: 179, expected: 180, .. }), "{err}");
    assert!(err.to_string().contains("OIHW [5, 4, 3, 3]"), "{err}");
    let err = PackedConv2d::new(&[0.0; 180], &[0.0; 4], spec3x3()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "bias", got: 4, expected: 5, .. }), "{err}");
}

#[test]
fn packing_rejects_zero_fields_and_unfit_algorithms() {
    let err = PackedConv2d::new(&[], &[], ConvSpec { in_channels: 0, ..spec3x3() }).unwrap_err();
    assert!(matches!(err, KernelError::InvalidSpec { field: "in_channels", value: 0, .. }), "{err}");
    assert!(err.to_string().contains("ConvSpec.in_channels"), "{err}");
    let err = PackedConv2d::new(&[], &[], ConvSpec { stride: 0, ..spec3x3() }).unwrap_err();
    assert!(matches!(err, KernelError::InvalidSpec { field: "stride", .. }), "{err}");
    let options = PackOptions { isa: None, algorithm: Some(Algorithm::Gemm1x1) };
    let err = PackedConv2d::with_options(&[0.0; 180], &[0.0; 5], spec3x3(), options).unwrap_err();
    assert!(matches!(err, KernelError::AlgorithmUnsupported { algorithm: Algorithm::Gemm1x1, .. }), "{err}");
    let options = PackOptions { isa: None, algorithm: Some(Algorithm::Winograd4x4) };
    let strided = ConvSpec { stride: 2, ..spec3x3() };
    let err = PackedConv2d::with_options(&[0.0; 180], &[0.0; 5], strided, options).unwrap_err();
    assert!(matches!(err, KernelError::AlgorithmUnsupported { algorithm: Algorithm::Winograd4x4, .. }), "{err}");
}

#[test]
fn forward_rejects_wrong_input_output_and_residual_lengths() {
    let conv = PackedConv2d::new(&[0.0; 180], &[0.0; 5], spec3x3()).unwrap();
    let input = vec![0.0; 2 * 6 * 7 * 4];
    let mut out = vec![0.0; 2 * 6 * 7 * 5];
    let err = conv.forward(&input[1..], [2, 6, 7], &mut out, Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "input", .. }), "{err}");
    assert!(err.to_string().contains("NHWC [2, 6, 7, 4]"), "{err}");
    let err = conv.forward(&input, [2, 6, 7], &mut out[1..], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "output", .. }), "{err}");
    let residual = vec![0.0; 5];
    let err = conv.forward(&input, [2, 6, 7], &mut out, Epilogue::residual_relu(&residual)).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "residual", got: 5, .. }), "{err}");
    conv.forward(&input, [2, 6, 7], &mut out, Epilogue::relu()).expect("right sizes run");
    // The buffer `forward_vec` makes has the output's length; the other buffers are checked alike.
    let err = conv.forward_vec(&input[1..], [2, 6, 7], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "input", .. }), "{err}");
    let err = conv.forward_vec(&input, [2, 6, 7], Epilogue::residual_relu(&residual)).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "residual", got: 5, .. }), "{err}");
    assert_eq!(conv.forward_vec(&input, [2, 6, 7], Epilogue::relu()).expect("right sizes run").len(), out.len());
}

#[test]
fn forward_rejects_inputs_smaller_than_the_kernel() {
    let spec = ConvSpec { in_channels: 1, out_channels: 1, kernel: 7, stride: 2, padding: 1 };
    let conv = PackedConv2d::new(&[0.0; 49], &[0.0], spec).unwrap();
    let err = conv.forward(&[0.0; 4], [1, 2, 2], &mut [], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::InputTooSmall { height: 2, width: 2, kernel: 7, padding: 1 }), "{err}");
    let err = conv.forward_vec(&[0.0; 4], [1, 2, 2], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::InputTooSmall { height: 2, width: 2, kernel: 7, padding: 1 }), "{err}");
}

#[test]
fn an_empty_batch_is_no_work() {
    let conv = PackedConv2d::new(&[0.0; 180], &[0.0; 5], spec3x3()).unwrap();
    conv.forward(&[], [0, 6, 7], &mut [], Epilogue::bias()).expect("nothing to do");
    assert!(conv.forward_vec(&[], [0, 6, 7], Epilogue::bias()).expect("nothing to do").is_empty());
}

#[test]
fn transposed_conv_checks_its_buffers() {
    let spec = ConvTransposeSpec { in_channels: 3, out_channels: 2, kernel: 2 };
    let err = PackedConvTranspose2d::new(&[0.0; 23], &[0.0; 2], spec).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "weight", expected: 24, .. }), "{err}");
    assert!(err.to_string().contains("IOHW [3, 2, 2, 2]"), "{err}");
    let conv = PackedConvTranspose2d::new(&[0.0; 24], &[0.0; 2], spec).unwrap();
    assert_eq!(conv.output_hw([5, 4]), [10, 8]);
    let mut out = vec![0.0; 10 * 8 * 2];
    let err = conv.forward(&[0.0; 5 * 4 * 3], [1, 5, 4], &mut out[1..], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "output", .. }), "{err}");
    let err = conv.forward_vec(&[0.0; 5 * 4 * 3 - 1], [1, 5, 4], Epilogue::bias()).unwrap_err();
    assert!(matches!(err, KernelError::BufferLength { buffer: "input", .. }), "{err}");
    assert_eq!(conv.forward_vec(&[0.0; 5 * 4 * 3], [1, 5, 4], Epilogue::bias()).expect("fits").len(), out.len());
    let err = PackedConvTranspose2d::new(&[], &[], ConvTransposeSpec { kernel: 0, ..spec }).unwrap_err();
    assert!(matches!(err, KernelError::InvalidSpec { field: "kernel", .. }), "{err}");
}

#[test]
fn unavailable_instruction_sets_are_refused() {
    for isa in Isa::ALL {
        let options = PackOptions { isa: Some(isa), algorithm: None };
        let packed = PackedConv2d::with_options(&[0.0; 180], &[0.0; 5], spec3x3(), options);
        if isa.is_available() {
            assert_eq!(packed.unwrap().isa(), isa);
        } else {
            assert!(matches!(packed.unwrap_err(), KernelError::IsaUnavailable { isa: i } if i == isa));
        }
    }
}

#[test]
fn packed_convs_can_be_shared_between_threads() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<PackedConv2d>();
    send_sync::<PackedConvTranspose2d>();
}
