"""Captions built from the Bandai-Namco content x style labels (the data has no free text)."""
from __future__ import annotations

# content -> (present-tense verb phrases, gerund phrases)
CONTENT = {
    "walk": (["walks forward", "walks straight ahead"], ["walking forward", "taking a walk"]),
    "run": (["runs forward", "jogs ahead"], ["running forward", "jogging"]),
    "dash": (["dashes forward", "sprints ahead"], ["sprinting", "dashing forward"]),
    "walk-back": (["walks backwards", "steps backwards"], ["walking backwards", "backing up"]),
    "walk-left": (["walks to the left", "moves to the left on foot"], ["walking to the left", "heading left on foot"]),
    "walk-right": (["walks to the right", "moves to the right on foot"], ["walking to the right", "heading right on foot"]),
    "walk-turn-left": (["walks and turns left", "walks, turning to the left"], ["walking and turning left", "walking, turning to the left"]),
    "walk-turn-right": (["walks and turns right", "walks, turning to the right"], ["walking and turning right", "walking, turning to the right"]),
    "bow": (["bows", "takes a bow"], ["bowing", "bowing politely"]),
    "bye": (["waves goodbye", "says bye with a wave"], ["waving goodbye", "waving bye"]),
    "byebye": (["waves goodbye with both hands", "waves bye-bye eagerly"], ["waving bye-bye", "waving goodbye repeatedly"]),
    "guide": (["points the way", "gestures to show the way"], ["guiding someone with a gesture", "pointing the way"]),
    "respond": (["responds with a gesture", "answers with a nod and a gesture"], ["responding to someone", "replying with a gesture"]),
    "call": (["calls someone over", "beckons someone"], ["calling out to someone", "beckoning"]),
    "punch": (["throws a punch", "punches"], ["punching", "throwing punches"]),
    "kick": (["kicks", "throws a kick"], ["kicking", "delivering a kick"]),
    "slash": (["slashes with a sword", "swings a blade"], ["slashing with a sword", "swinging a blade"]),
    "dance-long": (["dances", "performs a long dance"], ["dancing", "performing a dance routine"]),
    "dance-short": (["dances briefly", "does a short dance"], ["dancing briefly", "doing a short dance"]),
    "wave-both-hands": (["waves both hands", "waves with both hands"], ["waving both hands", "waving with both arms"]),
    "wave-left-hand": (["waves the left hand", "waves with the left hand"], ["waving the left hand", "waving with the left arm"]),
    "wave-right-hand": (["waves the right hand", "waves with the right hand"], ["waving the right hand", "waving with the right arm"]),
    "raise-up-both-hands": (["raises both hands", "lifts both arms up"], ["raising both hands", "lifting both arms overhead"]),
    "raise-up-left-hand": (["raises the left hand", "lifts the left arm up"], ["raising the left hand", "lifting the left arm"]),
    "raise-up-right-hand": (["raises the right hand", "lifts the right arm up"], ["raising the right hand", "lifting the right arm"]),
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
