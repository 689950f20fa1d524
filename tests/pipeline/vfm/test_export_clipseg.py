"""CLIPSeg export: prompts baked in, one channel per prompt, folded by the sidecar; offline tokens."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from tokenizers.pre_tokenizers import ByteLevel
from transformers import CLIPTokenizer

from superflow.pipeline.base.errors import ExportError
from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.settings import OnnxConfig
from superflow.pipeline.superpixels.onnx_sidecar import read_sidecar, sidecar_path
from superflow.pipeline.vfm.clipseg import HASHED_TOKENIZER, build_clipseg, hashed_token_ids, random_config
from superflow.pipeline.vfm.prompts import PROMPTS, prompt_vocabulary
from superflow.pipeline.vfm.weights import WeightSource
from tests.pipeline.vfm.conftest import CLIPSEG_SIZE

pytestmark = pytest.mark.slow  # the session export fixture takes ~20 s on one core

RANDOM = WeightSource("random-init", "", 3)


def test_sidecar_lists_the_prompts_and_their_classes(clipseg_export: tuple[Path, str]) -> None:
    model, output = clipseg_export
    assert "RANDOM-INIT (seed 3)" in output
    side = read_sidecar(sidecar_path(model), model)
    prompts, classes = prompt_vocabulary()
    assert side.vocabulary == prompts and side.classes == classes and side.arch == "clipseg"
    assert side.source["tokenizer"] == HASHED_TOKENIZER and side.random_init and side.source["seed"] == 3
    # Every nuScenes class has at least two phrasings, and the sky goes to ignore.
    assert {c for c, _ in PROMPTS} >= {"car", "vegetation", "ignore"} and min(len(p) for _, p in PROMPTS) >= 2
    backend = OnnxBackend(OnnxConfig(str(model)))
    assert backend.contract.channels == len(prompts) and backend.contract.input_size == CLIPSEG_SIZE
    assert backend.num_classes == 17


def test_baked_prompts_equal_clipseg_own_forward() -> None:
    built = build_clipseg(RANDOM, tiny=True, input_size=CLIPSEG_SIZE)
    prompts = built.vocabulary
    ids, mask = hashed_token_ids(prompts, random_config(tiny=True, image_size=64))
    image = torch.from_numpy(np.random.default_rng(2).standard_normal((1, 3, *CLIPSEG_SIZE), dtype=np.float32))
    with torch.no_grad():
        ours = built.module(image)
        for j in (0, 7, len(prompts) - 1):
            theirs = built.library(input_ids=ids[j : j + 1], attention_mask=mask[j : j + 1], pixel_values=image).logits
            torch.testing.assert_close(ours[0, j], theirs.reshape(CLIPSEG_SIZE), rtol=1e-5, atol=1e-5)


def test_onnxruntime_matches_torch_on_random_input(clipseg_export: tuple[Path, str]) -> None:
    module = build_clipseg(RANDOM, tiny=True, input_size=CLIPSEG_SIZE).module
    image = torch.from_numpy(np.random.default_rng(5).standard_normal((3, 3, *CLIPSEG_SIZE), dtype=np.float32))
    with torch.no_grad():
        expected = module(image).numpy()
    (got,) = ort.InferenceSession(str(clipseg_export[0])).run(["logits"], {"image": image.numpy()})
    diff = float(np.abs(got - expected).max())
    print(f"clipseg tiny 64x64: torch vs onnxruntime max |diff| {diff:.3g} (scale {np.abs(expected).max():.3g})")
    assert got.shape == expected.shape == (3, len(module.conditional), *CLIPSEG_SIZE)
    assert diff < 1e-3 * max(1.0, float(np.abs(expected).max()))


def test_hashed_tokens_are_deterministic_and_bounded() -> None:
    config = random_config(tiny=True, image_size=64)
    ids, mask = hashed_token_ids(["a parked car", "a parked car", "the sky"], config)
    assert torch.equal(ids[0], ids[1]) and not torch.equal(ids[0], ids[2])
    assert ids[0, 0] == config.text_config.bos_token_id and ids[0, 4] == config.text_config.eos_token_id
    assert int(mask[0].sum()) == 5 and int(ids.max()) < config.text_config.vocab_size


def test_non_square_input_is_refused() -> None:
    with pytest.raises(ExportError, match="square"):
        build_clipseg(RANDOM, tiny=True, input_size=(64, 128))


def test_folder_without_tokenizer_names_the_folder_and_the_fix(tmp_path: Path) -> None:
    folder = tmp_path / "clipseg-no-tokenizer"
    build_clipseg(RANDOM, tiny=True, input_size=CLIPSEG_SIZE).library.save_pretrained(folder)
    with pytest.raises(ExportError, match=r"clipseg-no-tokenizer.*save_pretrained"):
        build_clipseg(WeightSource("folder", str(folder)), tiny=False, input_size=CLIPSEG_SIZE)


def _byte_level_clip_tokenizer(folder: Path) -> None:
    """A CLIP tokenizer with no merges: every byte is a token (514 ids), enough to encode any prompt."""
    alphabet = ByteLevel.alphabet()
    vocab = {c: i for i, c in enumerate(alphabet)}
    vocab.update({f"{c}</w>": len(alphabet) + i for i, c in enumerate(alphabet)})
    vocab.update({"<|startoftext|>": len(vocab), "<|endoftext|>": len(vocab) + 1})
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt")).save_pretrained(folder)


def test_folder_tokenizer_encodes_the_prompts(tmp_path: Path) -> None:
    folder = tmp_path / "clipseg-with-tokenizer"
    random = build_clipseg(RANDOM, tiny=True, input_size=CLIPSEG_SIZE)
    random.library.save_pretrained(folder)
    _byte_level_clip_tokenizer(folder)
    built = build_clipseg(WeightSource("folder", str(folder)), tiny=False, input_size=CLIPSEG_SIZE)
    assert built.provenance["tokenizer"] == f"CLIPTokenizer from {folder}"
    tokens = CLIPTokenizer.from_pretrained(folder)(list(built.vocabulary), padding="max_length", max_length=16,
                                                   truncation=True, return_tensors="pt")
    with torch.no_grad():
        expected = built.library.get_conditional_embeddings(batch_size=len(built.vocabulary), **tokens)
    torch.testing.assert_close(built.module.conditional, expected)
    assert not torch.allclose(built.module.conditional, random.module.conditional)  # other tokens than hashed
