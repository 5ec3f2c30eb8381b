"""The built-in example: generate a clip, write it as video.json, run the pipeline on it, draw it."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from fieldsdk import plots
from fieldsdk.core.errors import InputError
from fieldsdk.io.videojson import write_video_json
from fieldsdk.pipeline import Pipeline
from fieldsdk.synth import SynthConfig, generate_sequence


def demo_sequence(frames: int = 300, seed: int = 0):
    """A small simulated broadcast clip (``fieldsdk.synth``; 22 players and a referee, noisy
    upstream observations, exact ground truth): generated, not real data."""
    return generate_sequence(SynthConfig(frames=frames), seed=seed, name="demo")


#: (initializer, refiner, smoother) of the demo's runs: geometry alone, geometry smoothed along
#: the tracks (the paper's ray-ground and the whole-skeleton fit), and the learned refiner with
#: the smoother (the defaults with ``--refiner tcn``; last: the pictures draw it)
DEMO_PIPELINES = (("ray-ground", "none", "none"), ("contact-aware", "none", "none"),
                  ("ray-ground", "none", "rts"), ("skeleton-fit", "none", "rts"), ("ray-ground", "tcn", "rts"))


def next_steps(out: Path, video: Path, poses: Path, frame: int) -> list[str]:
    """The commands to try after the demo, on its own files."""
    return [
        f"fieldsdk plot {poses} --video {video} --kind skeleton3d --frame {frame} --out {out / 'skeleton3d.png'}",
        f"fieldsdk run {video} --refiner tcn --out {out / 'poses.npz'}",
        f"fieldsdk export {out / 'poses.npz'} --format csv --video {video} --out {out / 'poses.csv'}",
    ]


def run_demo(out: Path, echo: Callable[[str], None] = print, pictures: bool = True) -> dict:
    """Simulate the example clip into ``out``, run five pipelines on it and print what they
    measured; with ``pictures``, draw the top view and the broadcast overlay of the learned
    refiner's result (needs the plot extra: matplotlib, mplsoccer); end with what to try next."""
    out = Path(out)
    seq = demo_sequence()
    video = write_video_json(seq, out / "demo.video.json")
    echo(f"example clip: {video} ({seq.num_frames} frames, {seq.num_players} tracks; generated, not real data)")
    summaries = {}
    result = path = None
    for init, ref, smoother in DEMO_PIPELINES:
        pipe = Pipeline(initializer=init, refiner=ref, smoother=smoother)
        result = pipe.run(video)
        key = "+".join((init, ref, smoother))
        path = result.save(out / f"poses_{key.replace('+', '_')}.npz")
        summaries[key] = result.summary()
        label = " + ".join(s for s in (init, ref, smoother) if s != "none")
        echo(f"[{label}] " + result.format_summary() + f" -> {path}")
    frame = plots.busiest_frame(result)
    if pictures:
        try:
            drawn = plots.quicklook(seq, result, out, frame=frame)
        except (ImportError, InputError) as exc:     # the plot extra is not installed
            echo(f"pictures skipped ({exc}); pip install 'fieldsdk[plot]' to draw them")
        else:
            echo(f"pictures of frame {frame} (ray-ground + tcn + rts, ground truth as hollow rings): "
                 + ", ".join(str(p) for p in drawn))
    echo("next, try:")
    for cmd in next_steps(out, video, path, frame):
        echo(f"  {cmd}")
    return summaries
