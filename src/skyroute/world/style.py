"""Regional styles and domain randomisation of the synthetic city.

A `Style` holds every choice the city generator and the camera make beyond the random
layout of one city: street widths and spacing, materials and colour ranges (roads,
sidewalks, roofs, grass, bare ground, water), how blocks are built (ordinary lots or
tightly packed informal housing), water features (canals, ponds, pools), the sun's range,
and a `Look` (shadow strength, haze, white balance, gamma, blur, sensor noise,
JPEG). Drawn per scene, they keep a network from seeing only one city's colours and one
camera (whether that helps on real photos is for training to measure).

`classic` is the original city, value for value (its scenes are bit-identical to those
made before styles existed). Every other style is *drawn* from a seed: `draw_style(name,
seed)` picks materials from the region's ranges with its own generator, so the same seed
and style give the same scene, and the city's own random draws are not disturbed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from skyroute.classes import id_of
from skyroute.errors import SkyrouteError

VEG = id_of("vegetation")
BARE = id_of("bare_ground")

#: Regional styles a `random` scene draws from (equally likely).
REGIONS: tuple[str, ...] = ("temperate", "arid", "dense")
#: Every name `make_scene(style=...)` and `skyroute dataset make --style` accept.
STYLE_NAMES: tuple[str, ...] = ("classic", "random", *REGIONS)

Range = tuple[float, float]
RGBRange = tuple[Range, Range, Range]


@dataclass(frozen=True)
class Look:
    """The camera and the light: applied to the rendered photo, never to the labels.

    `ambient` is the light left in a shadow (1 − shadow strength); `haze` the share of
    `haze_rgb` mixed in; `gains` a white-balance error per channel; `gamma` the tone
    curve; `blur_px` the optics; `noise_sd` sensor noise (grey levels);
    `jpeg_quality` 0 for none, else the JPEG quality the photo went through.
    """

    ambient: float = 0.5
    haze: float = 0.0
    haze_rgb: tuple[float, float, float] = (200.0, 205.0, 215.0)
    gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gamma: float = 1.0
    blur_px: float = 0.55
    noise_sd: float = 2.2
    jpeg_quality: int = 0

    @property
    def clear_air(self) -> bool:
        """No haze, white-balance error or tone curve (the classic camera): the step that
        applies them is skipped, so classic photos stay bit-identical."""
        return self.haze == 0 and self.gains == (1.0, 1.0, 1.0) and self.gamma == 1.0


CLASSIC_ROOFS = (
    (150, 150, 150), (120, 118, 115), (175, 170, 160), (90, 90, 95), (160, 95, 75),
    (140, 80, 65), (185, 180, 170), (105, 110, 120), (200, 195, 185), (130, 120, 100),
    (95, 100, 90), (165, 150, 130))
CLASSIC_WALLS = (
    (200, 190, 175), (170, 165, 160), (150, 140, 130), (210, 200, 185), (140, 110, 95),
    (180, 175, 170), (120, 125, 135), (190, 170, 150))


@dataclass(frozen=True)
class Style:
    """What a city is made of and how it is photographed; see the module docstring.

    Defaults are the classic city. Ranges are `(low, high)` of a uniform draw made by the
    city generator; colours are RGB albedo (0–255) before lighting.
    """

    name: str = "classic"
    # streets
    road_widths: tuple[float, ...] = (6.0, 7.0, 8.0, 10.0, 12.0, 15.0)
    road_width_p: tuple[float, ...] = (0.15, 0.22, 0.18, 0.2, 0.15, 0.1)
    block_m: Range = (30.0, 90.0)  # street spacing beyond the road width
    sidewalk_m: Range = (1.8, 4.0)
    markings: bool = True
    canal_p: float = 0.0  # chance that one street is a canal (bridges at the crossings)
    # blocks: built, park, parking, bare lot
    block_p: tuple[float, ...] = (0.72, 0.14, 0.14)
    open_ground: int = VEG  # what unbuilt ground is (courtyards, gaps, bare lots)
    paved_p: float = 0.45  # share of built blocks with paved (sidewalk) courtyards
    pond_p: float = 0.0  # chance that a park holds a pond
    bare_patches: bool = False  # worn patches of lawn are labelled bare_ground
    # buildings
    informal: bool = False  # tightly packed small houses along narrow lanes
    setback_m: Range = (0.0, 3.0)  # a building's distance from each lot edge (under 1: 0)
    setback_p: float = 0.7  # chance of a setback on each side
    roofs: tuple[tuple[int, int, int], ...] = CLASSIC_ROOFS
    walls: tuple[tuple[int, int, int], ...] = CLASSIC_WALLS
    gravel_p: float = 0.0  # share of gravel (coarse-textured) flat roofs
    pool_p: float = 0.0  # chance that a building has a pool beside it
    # materials
    road_base: Range = (72.0, 108.0)
    road_tone: tuple[float, float, float] = (1.0, 1.0, 1.0)
    road_blue: float = 3.0  # added to the blue channel of roads (grey levels)
    walk_base: Range = (150.0, 195.0)
    walk_tone: tuple[float, float, float] = (1.0, 0.98, 0.93)
    grass: RGBRange = ((70.0, 105.0), (110.0, 145.0), (45.0, 70.0))
    dirt: tuple[float, float, float] = (120.0, 105.0, 80.0)
    bare: tuple[float, float, float] = (150.0, 130.0, 100.0)
    water: tuple[float, float, float] = (45.0, 75.0, 85.0)
    pool: tuple[float, float, float] = (90.0, 185.0, 210.0)
    leaves: RGBRange = ((40.0, 85.0), (75.0, 120.0), (30.0, 55.0))
    tree_k: float = 1.0  # multiplier on the tree_density option
    vehicle_k: float = 1.0  # multiplier on the vehicle_density option
    sun_elevation_deg: Range = (35.0, 70.0)
    look: Look = field(default_factory=Look)


CLASSIC = Style()


def check_style(name: str) -> str:
    """The style name itself, or a clear error naming the known ones."""
    if name not in STYLE_NAMES:
        raise SkyrouteError(f"unknown style {name!r}; known: {', '.join(STYLE_NAMES)}")
    return name


def draw_style(name: str, seed: int) -> Style:
    """The style of scene `seed`: classic as it is, a region's materials and look drawn
    from the seed, or (`random`) first a region, then its draws. Same seed, same style."""
    check_style(name)
    if name == "classic":
        return CLASSIC
    rng = np.random.default_rng([int(seed), 0x5743])  # its own stream: the city's is untouched
    if name == "random":
        name = REGIONS[int(rng.integers(len(REGIONS)))]
    return _REGION[name](rng)


# --------------------------------------------------------------------------- drawing


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _jitter(rng: np.random.Generator, rgb, amount: float) -> tuple[float, float, float]:
    col = np.asarray(rgb, np.float64) * (1.0 + rng.uniform(-amount, amount, 3))
    return tuple(float(x) for x in np.clip(col, 0, 255))


def _lerp_ranges(a: RGBRange, b: RGBRange, t: float) -> RGBRange:
    return tuple((lo_a + (lo_b - lo_a) * t, hi_a + (hi_b - hi_a) * t)
                 for (lo_a, hi_a), (lo_b, hi_b) in zip(a, b, strict=True))


GREEN: RGBRange = CLASSIC.grass
DRY: RGBRange = ((145.0, 175.0), (130.0, 152.0), (85.0, 105.0))
LEAF_DRY: RGBRange = ((75.0, 110.0), (85.0, 115.0), (50.0, 72.0))

#: Road surfaces: (base brightness range, colour tone).
ROAD_MATERIALS = {
    "asphalt": ((50.0, 112.0), (1.0, 1.0, 1.03)),
    "concrete": ((135.0, 185.0), (1.0, 0.98, 0.93)),
    "dusty": ((105.0, 150.0), (1.1, 1.0, 0.84)),
}
TEMPERATE_ROOFS = CLASSIC_ROOFS + (
    (170, 62, 45), (60, 65, 75), (80, 110, 90), (70, 90, 130), (220, 220, 215),
    (125, 60, 50), (45, 48, 52))
ARID_ROOFS = (
    (225, 215, 195), (235, 230, 220), (205, 190, 165), (215, 200, 175), (190, 180, 165),
    (240, 238, 232), (200, 170, 140), (180, 160, 130), (228, 220, 205))
ARID_WALLS = ((225, 210, 185), (215, 195, 165), (235, 225, 205), (200, 180, 150))
DENSE_ROOFS = (
    (150, 90, 60), (120, 75, 55), (165, 165, 165), (135, 140, 150), (70, 100, 150),
    (190, 185, 175), (100, 95, 90), (160, 130, 100), (175, 110, 70), (90, 110, 125),
    (60, 120, 160), (200, 200, 195))
DENSE_WALLS = ((190, 175, 150), (170, 160, 150), (160, 120, 95), (200, 195, 185))


#: Open water: clear, algae-green, muddy, deep blue, dark (deep sea seen from above).
WATERS = ((45.0, 75.0, 85.0), (55.0, 85.0, 60.0), (95.0, 88.0, 65.0), (35.0, 60.0, 105.0),
          (22.0, 30.0, 38.0))
#: Sand and bare soil: orange desert sand, pale grey-beige fill, beige, grey dust.
SANDS = ((205.0, 180.0, 138.0), (196.0, 186.0, 168.0), (210.0, 196.0, 170.0),
         (178.0, 168.0, 152.0))
DIRTS = ((140.0, 122.0, 95.0), (150.0, 130.0, 100.0), (120.0, 108.0, 92.0))


def _road_material(rng: np.random.Generator, p: tuple[float, float, float]):
    """Asphalt, concrete or dusty (with chances `p`): brightness range and tone."""
    name = ("asphalt", "concrete", "dusty")[int(rng.choice(3, p=p))]
    (lo, hi), tone = ROAD_MATERIALS[name]
    return (lo, hi), _jitter(rng, tone, 0.03)


def _look(rng: np.random.Generator) -> Look:
    """A camera and light drawn for one photo."""
    return Look(
        ambient=_u(rng, 0.3, 0.75),
        haze=_u(rng, 0.0, 0.28) if rng.random() < 0.5 else 0.0,
        haze_rgb=_jitter(rng, (200.0, 205.0, 215.0), 0.06),
        gains=tuple(float(x) for x in 1.0 + rng.uniform(-0.08, 0.08, 3)),
        gamma=_u(rng, 0.85, 1.18),
        blur_px=_u(rng, 0.3, 1.4),
        noise_sd=_u(rng, 1.0, 6.0),
        jpeg_quality=int(rng.integers(35, 96)) if rng.random() < 0.6 else 0,
    )


def _common(rng: np.random.Generator, name: str, road_p, dryness: Range,
            bares: tuple[tuple[float, float, float], ...]) -> dict:
    """The draws every region makes: road material (chances `road_p`), dryness of the
    vegetation (in `dryness`), bare-ground colour (one of `bares`), water, the look."""
    road_base, road_tone = _road_material(rng, road_p)
    dry = _u(rng, *dryness)
    walk_lo = _u(rng, 125.0, 175.0)
    return dict(
        name=name, road_base=road_base, road_tone=road_tone, road_blue=0.0,
        walk_base=(walk_lo, walk_lo + 40.0),
        walk_tone=_jitter(rng, (1.0, 0.98, 0.93), 0.03),
        grass=_lerp_ranges(GREEN, DRY, dry),
        leaves=_lerp_ranges(CLASSIC.leaves, LEAF_DRY, 0.8 * dry),
        dirt=_jitter(rng, (125.0, 108.0, 82.0), 0.08),
        bare=_jitter(rng, bares[int(rng.integers(len(bares)))], 0.06),
        water=_jitter(rng, WATERS[int(rng.integers(len(WATERS)))], 0.12),
        pool=_jitter(rng, (90.0, 185.0, 210.0), 0.1),
        sun_elevation_deg=(20.0, 80.0), look=_look(rng),
        markings=bool(rng.random() < 0.85),
    )


def _temperate(rng: np.random.Generator) -> Style:
    c = _common(rng, "temperate", (0.6, 0.2, 0.2), (0.0, 0.55), DIRTS)
    return replace(CLASSIC, **c, roofs=TEMPERATE_ROOFS, gravel_p=_u(rng, 0.0, 0.3),
                   canal_p=0.35, pond_p=0.5, bare_patches=True, pool_p=0.04,
                   block_p=(0.68, 0.14, 0.12, 0.06))


def _arid(rng: np.random.Generator) -> Style:
    c = _common(rng, "arid", (0.45, 0.2, 0.35), (0.55, 1.0), SANDS)
    return replace(CLASSIC, **c, roofs=ARID_ROOFS, walls=ARID_WALLS,
                   gravel_p=_u(rng, 0.1, 0.5), open_ground=BARE, pond_p=0.15, pool_p=0.4,
                   setback_m=(1.5, 5.0), setback_p=1.0, paved_p=0.25,
                   block_p=(0.62, 0.08, 0.12, 0.18), tree_k=_u(rng, 0.15, 0.45),
                   vehicle_k=_u(rng, 0.5, 1.0))


def _dense(rng: np.random.Generator) -> Style:
    c = _common(rng, "dense", (0.3, 0.2, 0.5), (0.3, 0.9), DIRTS + SANDS[1:2])
    c["markings"] = bool(rng.random() < 0.3)
    return replace(CLASSIC, **c, roofs=DENSE_ROOFS, walls=DENSE_WALLS, informal=True,
                   road_widths=(4.0, 5.0, 6.0, 7.0, 8.0), road_width_p=(0.2, 0.3, 0.25, 0.15, 0.1),
                   block_m=(25.0, 60.0), sidewalk_m=(0.6, 1.6), open_ground=BARE,
                   canal_p=0.15, block_p=(0.9, 0.03, 0.02, 0.05), paved_p=0.1,
                   tree_k=_u(rng, 0.1, 0.4), vehicle_k=_u(rng, 0.2, 0.6))


_REGION = {"temperate": _temperate, "arid": _arid, "dense": _dense}
