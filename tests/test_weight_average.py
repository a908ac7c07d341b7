"""model.weight_average: the mean of several networks' weights, and BatchNorm statistics
re-estimated for it. References are computed here independently: the mean tensor by tensor,
and the first BatchNorm's input statistics from the convolution applied by hand."""

from __future__ import annotations

import pytest
import torch

from model import checkpoint as CK
from model.errors import InputError
from model.network import MotioNet, NetworkConfig
from model.weight_average import average_weights, main, refresh_batch_norm

CFG = NetworkConfig(channels=8, stages=2, dropout=0.0)


def _saved(tmp_path, name: str, seed: int, cfg: NetworkConfig = CFG) -> tuple:
    torch.manual_seed(seed)
    net = MotioNet(cfg)
    with torch.no_grad():  # BatchNorm statistics that differ between the files, as after training
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-1, 1)
                m.running_var.uniform_(0.5, 2)
                m.num_batches_tracked.fill_(seed + 10)
    path = tmp_path / name
    CK.export_weights({"network_config": cfg.to_dict(), "model": net.state_dict()}, path, half=False)
    return path, {k: v.clone() for k, v in net.state_dict().items()}


def test_average_is_the_tensor_by_tensor_mean_and_counters_come_from_the_first(tmp_path):
    files = [_saved(tmp_path, f"{i}.pt", seed) for i, seed in enumerate((1, 2, 3))]
    avg = average_weights([p for p, _ in files])
    assert avg["format"] == CK.WEIGHTS_FORMAT and avg["network_config"] == CFG.to_dict()
    states = [s for _, s in files]
    for key, value in avg["model"].items():
        if value.is_floating_point():
            expected = (states[0][key] + states[1][key] + states[2][key]) / 3.0
            torch.testing.assert_close(value, expected, rtol=0, atol=1e-6)
        else:
            assert torch.equal(value, states[0][key]), key
    # one of each kind of tensor really differs between the inputs (so the mean is not trivial)
    w = "rotation.head.weight"
    assert not torch.allclose(states[0][w], states[1][w])
    # and the result loads as a network
    CK.network_from_dict(avg)


def test_average_refuses_another_network_configuration_naming_the_file(tmp_path):
    a, _ = _saved(tmp_path, "a.pt", 1)
    b, _ = _saved(tmp_path, "wider.pt", 2, NetworkConfig(channels=16, stages=2, dropout=0.0))
    with pytest.raises(InputError) as err:
        average_weights([a, b])
    assert "wider.pt" in str(err.value) and "configuration" in str(err.value)


def test_refreshed_batch_norm_holds_the_statistics_of_its_input_on_the_batches(tmp_path):
    torch.manual_seed(0)
    net = MotioNet(CFG).eval()
    gen = torch.Generator().manual_seed(5)
    batches = [(torch.randn(4, 30, 17, 2, generator=gen) * 0.3, torch.ones(4, 30, 17)) for _ in range(3)]
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.fill_(7.0)  # stale statistics
                m.running_var.fill_(9.0)
    refresh_batch_norm(net, batches)
    assert not net.training
    # E_S's first block: conv -> BatchNorm. Its input is the conv of the encoded features, which
    # the refresh must not have changed (it touches statistics only).
    conv, bn = net.skeleton.body[0][0], net.skeleton.body[0][1]
    with torch.no_grad():
        outs = [conv(net.encode(uv, conf)) for uv, conf in batches]  # (4, C, 30) each
    # update_bn's cumulative average: the mean over batches of each batch's mean (equal sizes:
    # the mean over all), and of each batch's unbiased variance.
    mean = torch.stack([o.mean(dim=(0, 2)) for o in outs]).mean(0)
    var = torch.stack([o.transpose(0, 1).reshape(o.shape[1], -1).var(dim=1, unbiased=True) for o in outs]).mean(0)
    torch.testing.assert_close(bn.running_mean, mean, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(bn.running_var, var, rtol=1e-4, atol=1e-5)


def test_command_line_writes_a_loadable_fp16_file_of_the_mean(tmp_path, capsys):
    (a, sa), (b, sb) = _saved(tmp_path, "a.pt", 1), _saved(tmp_path, "b.pt", 2)
    out = tmp_path / "out" / "mean.pt"
    main([str(a), str(b), "--out", str(out)])
    assert "mean of 2 networks" in capsys.readouterr().out
    obj = CK.load_dict(out)
    head = obj["model"]["rotation.head.weight"]
    assert head.dtype == torch.float16
    torch.testing.assert_close(head.float(), ((sa["rotation.head.weight"] + sb["rotation.head.weight"]) / 2),
                               rtol=0, atol=2e-3)
    assert obj["metadata"]["averaged_from"] == [str(a), str(b)]
    CK.network_from_dict(obj, out)
