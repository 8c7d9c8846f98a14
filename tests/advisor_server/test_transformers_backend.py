"""The transformers backend on a tiny randomly initialised LLaVA built offline: a word-level
tokenizer made here, a CLIP image processor, saved to a temp directory, loaded back with
local_files_only and run through the server. The answer is noise; it must come out nil."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared import Frame
from tests.advisor_server.conftest import Car, server_config
from tests.conftest import Loopback

transformers = pytest.importorskip("transformers")
torch = pytest.importorskip("torch")

# No direction word in the vocabulary: the noise can never name one by chance.
WORDS = [
    "a",
    "toy",
    "car",
    "drives",
    "through",
    "hallway",
    "that",
    "might",
    "have",
    "obstacles",
    "please",
    "answer",
    "the",
    "following",
    "questions",
    "step",
    "by",
    "identify",
    "any",
    "obstacle",
    "in",
    "image",
    "describe",
    "position",
    "of",
    "empty",
    "space",
    "between",
    "and",
    "wall",
    "which",
    "is",
    "larger",
    "output",
    "direction",
    "as",
    "or",
    "user",
    "assistant",
    ":",
    ".",
    ",",
    "1",
    "2",
    "3",
    "4",
    "5",
]


def build_tiny_llava(directory: Path) -> Path:
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers

    torch.manual_seed(0)
    specials = ["<unk>", "<s>", "</s>", "<pad>", "<image>"]
    vocab = {word: i for i, word in enumerate(dict.fromkeys(specials + WORDS))}
    core = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    core.pre_tokenizer = pre_tokenizers.Whitespace()
    core.decoder = decoders.WordPiece(prefix="##")
    tokenizer = transformers.PreTrainedTokenizerFast(
        tokenizer_object=core, unk_token="<unk>", bos_token="<s>", eos_token="</s>",
        pad_token="<pad>",
    )  # fmt: skip
    tokenizer.add_special_tokens({"additional_special_tokens": ["<image>"]})
    chat_template = (
        "{% for m in messages %}{{ m['role'] }} : {% for c in m['content'] %}"
        "{% if c['type'] == 'image' %}<image> {% else %}{{ c['text'] }} {% endif %}"
        "{% endfor %}{% endfor %}{% if add_generation_prompt %}assistant :{% endif %}"
    )
    processor = transformers.LlavaProcessor(
        image_processor=transformers.CLIPImageProcessor(
            size={"shortest_edge": 28}, crop_size={"height": 28, "width": 28}
        ),
        tokenizer=tokenizer,
        patch_size=14,
        vision_feature_select_strategy="default",
        num_additional_image_tokens=1,  # CLIP's class token
        chat_template=chat_template,
        image_token="<image>",
    )
    config = transformers.LlavaConfig(
        vision_config=transformers.CLIPVisionConfig(
            hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
            image_size=28, patch_size=14, projection_dim=16,
        ),
        text_config=transformers.LlamaConfig(
            vocab_size=len(vocab) + 1, hidden_size=16, intermediate_size=32,
            num_hidden_layers=1, num_attention_heads=2, num_key_value_heads=2,
            max_position_embeddings=512,
        ),
        image_token_index=tokenizer.convert_tokens_to_ids("<image>"),
        vision_feature_layer=-1,
    )  # fmt: skip
    model_dir = directory / "tiny-llava"
    transformers.LlavaForConditionalGeneration(config).save_pretrained(model_dir)
    processor.save_pretrained(model_dir)
    return model_dir


def test_tiny_llava_noise_gives_nil(tmp_path: Path, loopback: Loopback, car: Car) -> None:
    import numpy as np

    from advisor_server import AdvisorServer
    from advisor_server.prompts import load_prompt
    from shared import encode_jpeg

    model_dir = build_tiny_llava(tmp_path)
    assert load_prompt("cot", "x")  # the real prompt goes in; its unknown words become <unk>
    config = server_config(loopback, backend="transformers", model_dir=model_dir, timeout_s=60.0)
    with AdvisorServer(config, session=loopback.server) as server:
        assert server.backend.model == "tiny-llava"
        image = encode_jpeg(np.random.default_rng(0).integers(0, 255, (160, 320, 3), np.uint8), 85)
        car.send(Frame(vehicle="car-1", seq=1, t_capture_ns=5, width=320, height=160, image=image))
        (answer,) = car.collect(1, timeout_s=60)
    assert answer.command is None
    assert answer.backend == "transformers" and answer.model == "tiny-llava"
    assert answer.reasoning is not None and answer.reasoning.startswith("[no command:")


def test_missing_model_dir_is_a_config_error(tmp_path: Path, loopback: Loopback) -> None:
    from advisor_server import AdvisorServer
    from shared import ConfigError

    config = server_config(loopback, backend="transformers", model_dir=tmp_path / "nothing")
    with pytest.raises(ConfigError):
        AdvisorServer(config, session=loopback.server).start()


def test_a_package_the_model_needs_is_named_in_one_line(
    tmp_path: Path, loopback: Loopback, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What a tiny Qwen2-VL gives without torchvision (its image processor needs it): the
    server names the package instead of dying with a traceback. (Qwen2-VL itself is a check
    for a GPU box: no torchvision loads beside the CPU torch pinned here.)"""
    from advisor_server import AdvisorServer
    from shared import ConfigError

    def needs_torchvision(*args: object, **kwargs: object) -> None:
        raise ImportError(
            "Qwen2VLImageProcessorFast requires the Torchvision library but it was not found "
            "in your environment."
        )

    monkeypatch.setattr(transformers.AutoProcessor, "from_pretrained", needs_torchvision)
    config = server_config(loopback, backend="transformers", model_dir=build_tiny_llava(tmp_path))
    with pytest.raises(ConfigError) as caught:
        AdvisorServer(config, session=loopback.server).start()
    message = str(caught.value)
    assert "needs torchvision, which is not installed here" in message
    assert "matches your torch" in message and "\n" not in message
