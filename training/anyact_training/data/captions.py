"""Captions: Bandai-Namco takes from their content x style labels (the data has no free text); CMU
takes from their trial descriptions (`cmu_captions`). Four short lower-case captions per take."""
from __future__ import annotations

# content -> (present-tense verb phrases, gerund phrases)
CONTENT = {
    "walk": (["walks forward", "walks straight ahead"], ["walking forward", "taking a walk"]),
    "run": (["runs forward", "jogs ahead"], ["running forward", "jogging"]),
    "dash": (["dashes forward", "sprints ahead"], ["sprinting", "dashing forward"]),
    "walk-back": (["walks backwards", "steps backwards"], ["walking backwards", "backing up"]),
    "walk-left": (["walks to the left", "moves to the left on foot"], ["walking to the left", "heading left on foot"]),
    "walk-right": (["walks to the right", "moves to the right on foot"], ["walking to the right", "heading right on foot"]),
    "walk-turn-left": (["walks and turns left", "walks, turning to the left"],
                       ["walking and turning left", "walking, turning to the left"]),
    "walk-turn-right": (["walks and turns right", "walks, turning to the right"],
                        ["walking and turning right", "walking, turning to the right"]),
    "bow": (["bows", "takes a bow"], ["bowing", "bowing politely"]),
    "bye": (["waves goodbye", "says bye with a wave"], ["waving goodbye", "waving bye"]),
    "byebye": (["waves goodbye with both hands", "waves bye-bye eagerly"], ["waving bye-bye", "waving goodbye repeatedly"]),
    "guide": (["points the way", "gestures to show the way"], ["guiding someone with a gesture", "pointing the way"]),
    "respond": (["responds with a gesture", "answers with a nod and a gesture"],
                ["responding to someone", "replying with a gesture"]),
    "call": (["calls someone over", "beckons someone"], ["calling out to someone", "beckoning"]),
    "punch": (["throws a punch", "punches"], ["punching", "throwing punches"]),
    "kick": (["kicks", "throws a kick"], ["kicking", "delivering a kick"]),
    "slash": (["slashes with a sword", "swings a blade"], ["slashing with a sword", "swinging a blade"]),
    "dance-long": (["dances", "performs a long dance"], ["dancing", "performing a dance routine"]),
    "dance-short": (["dances briefly", "does a short dance"], ["dancing briefly", "doing a short dance"]),
    "wave-both-hands": (["waves both hands", "waves with both hands"], ["waving both hands", "waving with both arms"]),
    "wave-left-hand": (["waves the left hand", "waves with the left hand"], ["waving the left hand", "waving with the left arm"]),
    "wave-right-hand": (["waves the right hand", "waves with the right hand"],
                        ["waving the right hand", "waving with the right arm"]),
    "raise-up-both-hands": (["raises both hands", "lifts both arms up"], ["raising both hands", "lifting both arms overhead"]),
    "raise-up-left-hand": (["raises the left hand", "lifts the left arm up"], ["raising the left hand", "lifting the left arm"]),
    "raise-up-right-hand": (["raises the right hand", "lifts the right arm up"],
                            ["raising the right hand", "lifting the right arm"]),
}

# style -> (subjects, adverbial phrase)
STYLE = {
    "normal": (["a person", "someone"], "normally"),
    "happy": (["a happy person", "someone cheerful"], "happily"),
    "sad": (["a sad person", "someone unhappy"], "sadly"),
    "angry": (["an angry person", "someone furious"], "angrily"),
    "proud": (["a proud person", "someone confident"], "proudly"),
    "not-confident": (["an unconfident person", "someone timid"], "timidly"),
    "masculinity": (["a masculine person", "someone manly"], "in a masculine way"),
    "masculine": (["a masculine person", "someone manly"], "in a masculine way"),
    "feminine": (["a feminine person", "someone graceful"], "in a feminine way"),
    "childish": (["a childish person", "someone like a child"], "childishly"),
    "old": (["an old person", "someone elderly"], "like an old person"),
    "elderly": (["an elderly person", "someone old"], "like an elderly person"),
    "tired": (["a tired person", "someone weary"], "wearily"),
    "exhausted": (["an exhausted person", "someone worn out"], "with exhaustion"),
    "active": (["an energetic person", "someone active"], "energetically"),
    "youthful": (["a youthful person", "someone young"], "youthfully"),
    "musical": (["a theatrical person", "someone like a musical performer"], "theatrically, like in a musical"),
    "giant": (["a giant", "someone huge and heavy"], "like a heavy giant"),
    "chimpira": (["a swaggering thug", "a street punk"], "with a thuggish swagger"),
}


def captions(content: str, style: str) -> list[str]:
    """Four phrasings for one take, e.g. ("walk-turn-left", "elderly") ->
    "an elderly person walks and turns left", "someone old walking, turning to the left", ..."""
    if content not in CONTENT:
        raise KeyError(f"no caption template for content {content!r}")
    if style not in STYLE:
        raise KeyError(f"no caption template for style {style!r}")
    verbs, gerunds = CONTENT[content]
    subjects, adverb = STYLE[style]
    out = [
        f"{subjects[0]} {verbs[0]}",
        f"{subjects[1]} {gerunds[1]}",
        f"a person {verbs[1]} {adverb}",
        f"{gerunds[0]} {adverb}",
    ]
    if style == "normal":
        out[2] = f"a person {verbs[1]}"
        out[3] = gerunds[0]
    return out


# ---- CMU (subjects 1-7): captions from the trial descriptions of `cmu-index.csv` ------------
# description -> (content group, four captions: the description as a sentence, then three
# style-free paraphrases). Every take has four captions, as the Bandai takes do.
_DANCE = ("a person dances ballet", "someone dancing ballet")
_DRIBBLE = "someone playing basketball"
CMU_DESCRIPTIONS: dict[str, tuple[str, tuple[str, str, str, str]]] = {
    "playground - forward jumps, turn around": ("jump", (
        "a person does forward jumps and turns around", "a person jumps forward",
        "a person hops forward with both feet", "someone jumping forward")),
    "playground - climb, sit, dangle legs, rock back, lower self to ground": ("climb", (
        "a person climbs, sits, dangles the legs and lowers down to the ground", "a person climbs up and sits",
        "a person climbs and gets down to the ground", "someone climbing and sitting")),
    "playground - climb, jump down, dangle, legs push off against": ("climb", (
        "a person climbs, jumps down and dangles", "a person climbs and jumps down",
        "a person jumps down from a height", "someone climbing and jumping down")),
    "walk": ("walk", ("a person walks", "a person walks forward", "a person takes a walk", "someone walking")),
    "slow walk": ("walk", ("a person walks slowly", "a person walks forward slowly", "a person strolls",
                           "someone walking slowly")),
    "brisk walk": ("walk", ("a person walks briskly", "a person walks forward quickly", "a person walks fast",
                            "someone walking briskly")),
    "run/jog": ("run", ("a person runs and jogs", "a person jogs forward", "a person runs forward", "someone jogging")),
    "jump, balance": ("jump", ("a person jumps and balances", "a person jumps and keeps the balance",
                               "a person jumps and lands on one leg", "someone jumping and balancing")),
    "punch/strike": ("punch", ("a person punches and strikes", "a person throws punches", "a person punches",
                               "someone punching")),
    "bend over, scoop up, rise, lift arm": ("pick-up", (
        "a person bends over, scoops something up, rises and lifts an arm", "a person picks something up from the ground",
        "a person bends down and stands back up", "someone bending over to pick something up")),
    "swordplay": ("swordplay", ("a person does swordplay", "a person fights with a sword", "a person swings a sword",
                                "someone fencing with a sword")),
    "wash self": ("wash", ("a person washes themself", "a person scrubs the body", "a person washes the arms and body",
                           "someone washing")),
    "walk on uneven terrain": ("walk-uneven", ("a person walks on uneven terrain", "a person walks over rough ground",
                                               "a person steps carefully over uneven ground",
                                               "someone walking on uneven ground")),
    "dance - expressive arms, pirouette": ("dance", (
        "a person dances with expressive arms and a pirouette", "a person dances and spins", *_DANCE)),
    "dance - sideways arabesque, turn step, folding arms": ("dance", (
        "a person dances a sideways arabesque and a turn step, folding the arms", "a person dances and turns", *_DANCE)),
    "dance - sideways arabesque, folding arms, bending back": ("dance", (
        "a person dances a sideways arabesque, folds the arms and bends back", "a person dances and bends back", *_DANCE)),
    "dance - quasi-cou-de-pied, raised leg above hip-height, jete en tourant": ("dance", (
        "a person dances, raises a leg above the hip and leaps while turning", "a person dances and leaps", *_DANCE)),
    "dance - cartwheel-like start, pirouettes, jete": ("dance", (
        "a person dances from a cartwheel-like start into pirouettes and a leap", "a person dances, spins and leaps",
        *_DANCE)),
    "dance - small jetes, attitude/arabesque, shifted-axis pirouette, turn": ("dance", (
        "a person dances small leaps, an arabesque and a pirouette", "a person dances, leaps and spins", *_DANCE)),
    "dance - rond de jambe in the air, jete, turn": ("dance", (
        "a person dances, circles a leg in the air, leaps and turns", "a person dances, leaps and turns", *_DANCE)),
    "dance - glissade devant, glissade derriere, attitude/arabesque": ("dance", (
        "a person dances gliding steps forward and back and an arabesque", "a person dances gliding steps", *_DANCE)),
    "dance - sideways steps, pirouette": ("dance", (
        "a person dances sideways steps and a pirouette", "a person dances and spins", *_DANCE)),
    "dance - arms held high, pointe tendue a terre, upper body rotation": ("dance", (
        "a person dances with arms held high, a pointed foot and a turning torso",
        "a person dances with raised arms", *_DANCE)),
    "dance - small jetes, pirouette": ("dance", (
        "a person dances small leaps and a pirouette", "a person dances, leaps and spins", *_DANCE)),
    "dance - retire derriere, attitude/arabesque": ("dance", (
        "a person dances, lifting one leg behind into an arabesque", "a person dances on one leg", *_DANCE)),
    "dance - coupe dessous, jete en tourant": ("dance", (
        "a person dances a cut step and a turning leap", "a person dances and leaps", *_DANCE)),
    "dance - coupe dessous, grand jete en tourant": ("dance", (
        "a person dances a cut step and a big turning leap", "a person dances and leaps high", *_DANCE)),
    "dance - attitude/arabesque, jete en tourant, bending back": ("dance", (
        "a person dances an arabesque and a turning leap and bends back", "a person dances and leaps", *_DANCE)),
    "basketball - forward dribble": ("dribble", (
        "a person dribbles a basketball forward", "a person dribbles a ball while moving forward",
        "a person bounces a basketball while walking", _DRIBBLE)),
    "basketball - backward dribble": ("dribble", (
        "a person dribbles a basketball backwards", "a person dribbles a ball while moving backwards",
        "a person backs up bouncing a basketball", _DRIBBLE)),
    "basketball - sideways dribble": ("dribble", (
        "a person dribbles a basketball sideways", "a person dribbles a ball while moving sideways",
        "a person steps sideways bouncing a basketball", _DRIBBLE)),
    "basketball - forward dribble, 90-degree left turns": ("dribble", (
        "a person dribbles a basketball forward and turns left", "a person dribbles a ball and turns to the left",
        "a person bounces a basketball, turning left", _DRIBBLE)),
    "basketball - forward dribble, 90-degree right turns": ("dribble", (
        "a person dribbles a basketball forward and turns right", "a person dribbles a ball and turns to the right",
        "a person bounces a basketball, turning right", _DRIBBLE)),
    "basketball - forward dribble, 90-degree right turns, crossover dribble": ("dribble", (
        "a person dribbles a basketball forward, turns right and crosses over", "a person dribbles a ball and turns right",
        "a person bounces a basketball from hand to hand", _DRIBBLE)),
    "basketball - crossover dribble, shoot": ("dribble", (
        "a person does a crossover dribble and shoots a basketball", "a person dribbles a ball and shoots",
        "a person shoots a basketball", _DRIBBLE)),
    "basketball - dribble, shoot": ("dribble", (
        "a person dribbles a basketball and shoots", "a person dribbles a ball and takes a shot",
        "a person shoots a basketball", _DRIBBLE)),
}


def cmu_captions(description: str) -> tuple[str, list[str]]:
    """(content group, four captions) for a CMU trial description, e.g. "walk" ->
    ("walk", ["a person walks", "a person walks forward", ...]). KeyError for an unknown one."""
    key = " ".join(description.strip().lower().split())
    if key not in CMU_DESCRIPTIONS:
        raise KeyError(f"no captions for the CMU description {description!r} (add it to captions.CMU_DESCRIPTIONS)")
    content, caps = CMU_DESCRIPTIONS[key]
    return content, list(caps)
