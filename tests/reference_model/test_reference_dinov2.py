"""The DINOv2 encoder: timm and official-hub key layouts, strict errors, position
embeddings, and (where timm imports) equality with timm's model."""

from __future__ import annotations

import importlib.util

import pytest
import torch
import torch.nn.functional as F

from reference_model.dinov2 import (
    DinoV2,
    DinoV2WeightsError,
    load_dinov2_weights,
    resample_pos_embed,
)

HAS_TIMM = importlib.util.find_spec("timm") is not None


def toy(img_size: int = 56, reg: int = 0) -> DinoV2:
    torch.manual_seed(0)
    m = DinoV2(32, 2, 2, img_size=img_size, reg_tokens=reg)
    with torch.no_grad():  # non-trivial layer scales so every block matters
        for p in m.parameters():
            if p.ndim == 1:
                p.normal_(0.0, 0.5)
    return m.eval()


def images(size: int = 56, B: int = 2) -> torch.Tensor:
    return torch.randn(B, 3, size, size, generator=torch.Generator().manual_seed(3))


def test_timm_layout_loads_strictly(tmp_path):
    ref = toy()
    keys = set(ref.state_dict())
    assert {"cls_token", "pos_embed", "patch_embed.proj.weight", "blocks.0.attn.qkv.weight",
            "blocks.0.ls1.gamma", "blocks.1.mlp.fc2.bias", "blocks.1.ls2.gamma",
            "norm.weight"} <= keys
    path = tmp_path / "timm.pth"
    torch.save(ref.state_dict(), path)
    fresh = DinoV2(32, 2, 2, img_size=56).eval()
    load_dinov2_weights(fresh, path)
    with torch.no_grad():
        assert torch.equal(fresh(images()), ref(images()))
        assert fresh(images()).shape == (2, 16, 32)  # (56 / 14)^2 patches


def test_safetensors_and_wrapped_files(tmp_path):
    from safetensors.torch import save_file

    ref = toy()
    save_file({k: v.contiguous() for k, v in ref.state_dict().items()}, tmp_path / "w.safetensors")
    torch.save({"model": {f"module.{k}": v for k, v in ref.state_dict().items()}},
               tmp_path / "wrapped.pt")
    for name in ("w.safetensors", "wrapped.pt"):
        fresh = DinoV2(32, 2, 2, img_size=56).eval()
        load_dinov2_weights(fresh, tmp_path / name)
        with torch.no_grad():
            assert torch.equal(fresh(images()), ref(images()))


def test_official_hub_layout(tmp_path):
    """mask_token dropped; chunked block names; registers moved to timm's layout."""
    ref = toy(reg=2)  # timm layout: no_embed_class, reg_token
    sd = ref.state_dict()
    cls_pos = torch.randn(1, 1, 32)
    official = {"mask_token": torch.zeros(1, 32), "register_tokens": sd["reg_token"],
                "cls_token": sd["cls_token"] - cls_pos,
                "pos_embed": torch.cat([cls_pos, sd["pos_embed"]], dim=1)}
    for k, v in sd.items():
        if k.startswith("blocks."):
            i, rest = k.split(".", 2)[1:]
            official[f"blocks.0.{i}.{rest}"] = v  # block_chunks layout
        elif k not in ("reg_token", "cls_token", "pos_embed"):
            official[k] = v
    torch.save(official, tmp_path / "dinov2_reg.pth")
    fresh = DinoV2(32, 2, 2, img_size=56, reg_tokens=2).eval()
    load_dinov2_weights(fresh, tmp_path / "dinov2_reg.pth")
    with torch.no_grad():
        torch.testing.assert_close(fresh(images()), ref(images()))
    plain = toy().state_dict()  # official without registers: only mask_token extra
    torch.save({**plain, "mask_token": torch.zeros(1, 32)}, tmp_path / "dinov2.pth")
    load_dinov2_weights(DinoV2(32, 2, 2, img_size=56), tmp_path / "dinov2.pth")


def test_strict_errors_list_every_key(tmp_path):
    sd = toy().state_dict()
    sd.pop("blocks.1.ls2.gamma")
    sd["blocks.2.attn.qkv.weight"] = torch.zeros(96, 32)
    sd["norm.weight"] = torch.zeros(16)
    torch.save(sd, tmp_path / "bad.pth")
    with pytest.raises(DinoV2WeightsError) as info:
        load_dinov2_weights(DinoV2(32, 2, 2, img_size=56), tmp_path / "bad.pth")
    msg = str(info.value)
    assert "missing keys (1): blocks.1.ls2.gamma" in msg
    assert "unexpected keys (1): blocks.2.attn.qkv.weight" in msg
    assert "norm.weight: file (16,), model (32,)" in msg
    with pytest.raises(FileNotFoundError, match="download it once"):
        load_dinov2_weights(DinoV2(32, 2, 2), tmp_path / "nope.pth")
    torch.save({"not": "tensors"}, tmp_path / "junk.pth")
    with pytest.raises(DinoV2WeightsError):
        load_dinov2_weights(DinoV2(32, 2, 2), tmp_path / "junk.pth")


def test_pos_embed_interpolation(tmp_path):
    ref = toy(img_size=56)  # grid 4 x 4
    torch.save(ref.state_dict(), tmp_path / "w.pth")
    big = DinoV2(32, 2, 2, img_size=84).eval()  # grid 6 x 6: resized on load
    load_dinov2_weights(big, tmp_path / "w.pth")
    pos = ref.pos_embed.detach()
    grid = pos[:, 1:].reshape(1, 4, 4, 32).permute(0, 3, 1, 2)
    want = F.interpolate(grid, size=(6, 6), mode="bicubic", antialias=True)
    want = torch.cat([pos[:, :1], want.permute(0, 2, 3, 1).reshape(1, 36, 32)], dim=1)
    torch.testing.assert_close(big.pos_embed.detach(), want)
    assert torch.equal(resample_pos_embed(pos, (4, 4), 1), pos)
    with torch.no_grad():  # on the fly: the 56-px model fed 84 px equals the resized one
        torch.testing.assert_close(ref(images(84)), big(images(84)))


@pytest.mark.skipif(not HAS_TIMM, reason="timm is not importable here (it needs torchvision); "
                    "runs where timm is installed")
@pytest.mark.parametrize("name,reg", [("vit_small_patch14_dinov2", 0),
                                      ("vit_small_patch14_reg4_dinov2", 4)])
def test_matches_timm(name, reg, tmp_path):
    import timm

    torch.manual_seed(0)
    theirs = timm.create_model(name, pretrained=False, num_classes=0, img_size=56,
                               dynamic_img_size=True).eval()
    with torch.no_grad():
        for p in theirs.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    torch.save(theirs.state_dict(), tmp_path / "timm.pth")
    ours = DinoV2.from_variant("vits14", img_size=56, reg_tokens=reg).eval()
    load_dinov2_weights(ours, tmp_path / "timm.pth")
    for size in (56, 84):
        x = images(size)
        with torch.no_grad():
            torch.testing.assert_close(ours.forward_tokens(x), theirs.forward_features(x),
                                       atol=1e-4, rtol=1e-4)
