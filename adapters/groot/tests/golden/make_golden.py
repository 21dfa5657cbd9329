"""Write the golden GR00T wire samples with Isaac-GR00T's own serializer (see README.md).

Run outside this repository's environment, with an Isaac-GR00T checkout on the path::

    PYTHONPATH=/path/to/Isaac-GR00T python make_golden.py n1.6-msgpack-numpy OUTDIR

It imports ``gr00t.eval.service.MsgSerializer`` (n1.5) or
``gr00t.policy.server_client.MsgSerializer`` (n1.6-*), builds the messages of
``messages.py`` (ModalityConfigs as upstream's own class) and writes
``OUTDIR/<revision>/<message>.msgpack``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import messages  # noqa: E402


def main(rev: str, out: str) -> None:
    if rev == "n1.5":
        from gr00t.data.dataset import ModalityConfig
        from gr00t.eval.service import MsgSerializer
    else:
        from gr00t.data.types import ModalityConfig
        from gr00t.policy.server_client import MsgSerializer
    folder = Path(out) / rev
    folder.mkdir(parents=True, exist_ok=True)
    samples = dict(messages.messages(rev))
    samples["modality_config.reply"] = {m: ModalityConfig(**fields)
                                        for m, fields in messages.modality(rev).items()}
    for name, message in samples.items():
        (folder / f"{name}.msgpack").write_bytes(MsgSerializer.to_bytes(message))
        print(folder / f"{name}.msgpack")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
