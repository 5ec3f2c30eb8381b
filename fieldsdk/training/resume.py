"""What a resumed training run must share with its checkpoint: the config (less the budget and the
machine's settings) and the data (each split's sequences and player-frames), and how they differ."""

from __future__ import annotations

from typing import Any

from fieldsdk.training.config import TrainConfig

#: settings a resumed run may change: the epoch/time budget (optim) and where it runs
RESUMABLE_OPTIM = ("epochs", "patience", "time_limit_min")
RESUMABLE_TOP = ("threads", "device")


def resumable_config(cfg: dict | None) -> dict | None:
    """A config with the fields a resumed run may change removed (fields added since the checkpoint was
    written take their defaults)."""
    if cfg is None:
        return None
    cfg = {k: v for k, v in cfg.items() if k not in RESUMABLE_TOP}    # before validating: the device is this
    try:                                                               # machine's, not the checkpoint's
        c = TrainConfig.model_validate(cfg).model_dump(mode="json")
    except ValueError:
        return cfg
    for k in RESUMABLE_OPTIM:
        c.get("optim", {}).pop(k, None)
    for k in RESUMABLE_TOP:
        c.pop(k, None)
    return c


def data_key_of(train: dict[str, Any], val: dict[str, Any]) -> dict[str, Any]:
    """What identifies a run's data: each split's sequences and player-frames (not where they lie)."""
    return {k: {"sequences": list(d.get("sequences", [])), "player_frames": d.get("player_frames")}
            for k, d in (("train", train), ("val", val))}


def data_difference(stored: dict[str, Any] | None, now: dict[str, Any]) -> str:
    """How a checkpoint's data differ from ``now`` ('' when the same, or unrecorded: older checkpoints)."""
    if stored is None:
        return ""
    out = []
    for k in ("train", "val"):
        a, b = stored.get(k) or {}, now.get(k) or {}
        sa, sb = list(a.get("sequences", [])), list(b.get("sequences", []))
        if sa != sb:
            new, gone = sorted(set(sb) - set(sa)), sorted(set(sa) - set(sb))
            out.append(f"{k}: {len(sa)} sequences there, {len(sb)} now" + (f", e.g. '{new[0]}' new" if new else "")
                       + (f", '{gone[0]}' gone" if gone else ""))
        elif a.get("player_frames") != b.get("player_frames"):
            out.append(f"{k}: {a.get('player_frames')} player-frames there, {b.get('player_frames')} now")
    return "; ".join(out)


def config_difference(a: Any, b: Any, key: str = "") -> str:
    """The settings in which two configs differ, ``KEY X there, Y now`` (nested keys dotted; '' when equal)."""
    if a == b:
        return ""
    if isinstance(a, dict) and isinstance(b, dict):
        parts = (config_difference(a.get(k), b.get(k), f"{key}.{k}" if key else str(k))
                 for k in sorted(set(a) | set(b), key=str))
        return ", ".join(p for p in parts if p)
    return f"{key or 'config'} {a!r} there, {b!r} now"
