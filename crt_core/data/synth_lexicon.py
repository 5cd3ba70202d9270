"""The words of the synthetic PFN-PIC's annotators (docs/design.md §4): names, synonyms and brand-like or
functional wording for each category, colour and shape words, pattern/size/shine/label phrases, sentence frames,
destination phrasings and politeness fillers. Every word here is a real English word or a plausible crowd-worker
phrase; weights are Zipf-like so that a few words are common and many are rare, as in crowd-sourced text.
"""
from __future__ import annotations

# category -> {name: weight}; the first is the commonest. Brand-like / functional names are the rare tail.
CATEGORY_WORDS: dict[str, dict[str, float]] = {
    "can": {"can": 8, "tin": 1.5, "soda can": 1.5, "aluminum can": .5, "drink can": .5, "soda": .4, "tin can": .4,
            "beer can": .2, "pop can": .2, "canned drink": .15, "cola can": .15, "energy drink": .1},
    "bottle": {"bottle": 8, "plastic bottle": 1.5, "drink bottle": .6, "water bottle": .6, "pet bottle": .3,
               "juice bottle": .3, "shampoo bottle": .2, "soda bottle": .2, "flask": .1, "lotion bottle": .1},
    "box": {"box": 7, "package": 1.5, "carton": 1, "small box": .8, "cardboard box": .6, "parcel": .3,
            "packet box": .2, "cereal box": .15, "gift box": .15, "case": .2},
    "tube": {"tube": 6, "toothpaste": 1, "cream tube": .6, "toothpaste tube": .6, "ointment": .2, "lotion": .2,
             "hand cream": .15, "squeeze tube": .15, "gel tube": .1},
    "cup": {"cup": 5, "mug": 4, "coffee mug": .5, "tea cup": .4, "coffee cup": .4, "beaker": .1, "teacup": .2},
    "ball": {"ball": 7, "rubber ball": 1, "toy ball": .5, "bouncy ball": .4, "tennis ball": .2, "sphere": .2,
             "baseball": .1, "softball": .1},
    "sandal": {"sandal": 4, "flip-flop": 2, "flip flop": 1, "slipper": 1.2, "shoe": .6, "thong": .1,
               "beach sandal": .2, "slide": .15, "footwear": .1},
    "glove": {"glove": 7, "work glove": 1, "rubber glove": .7, "mitten": .3, "gardening glove": .2,
              "cotton glove": .2, "kitchen glove": .15},
    "snack bag": {"snack bag": 2.5, "bag of chips": 1.5, "packet": 1.5, "sachet": 1, "bag": 1.5, "chips": .5,
                  "crisps packet": .3, "snack": .5, "pouch": .4, "candy bag": .2, "wrapper": .2},
    "jar": {"jar": 5, "pot": 1, "container": .3, "jam jar": .3, "glass jar": .2, "tub": .3, "canister": .15},
    "tissue box": {"tissue box": 5, "box of tissues": 1.5, "tissues": 1, "kleenex box": .5, "tissue": .6,
                   "tissue paper box": .2, "napkin box": .1},
    "spray bottle": {"spray bottle": 5, "spray": 1.5, "sprayer": 1, "spray can": .3, "cleaner": .4,
                     "detergent bottle": .3, "cleaning spray": .3, "bottle of cleaner": .15},
    "sponge": {"sponge": 7, "scrubber": 1, "scouring pad": .3, "dish sponge": .4, "kitchen sponge": .3,
               "scrub": .15},
    "plastic wrap": {"plastic wrap": 3, "wrap": 2, "cling film": 1, "saran wrap": 1, "food wrap": .4,
                     "roll of wrap": .3, "cling wrap": .3, "kitchen wrap": .2},
    "tape": {"tape": 4, "roll of tape": 2, "tape roll": 1, "duct tape": .3, "packing tape": .3,
             "masking tape": .2, "scotch tape": .2},
    "marker": {"marker": 5, "pen": 2, "marker pen": 1, "felt pen": .4, "highlighter": .4, "sharpie": .3,
               "magic marker": .2, "felt tip": .1},
    "remote control": {"remote control": 3, "remote": 4, "controller": 1, "tv remote": .6, "clicker": .2,
                       "remote controller": .3},
    "notebook": {"notebook": 5, "notepad": 1.2, "book": 1, "exercise book": .3, "note book": .3,
                 "spiral notebook": .3, "journal": .2, "memo pad": .2},
    "toothbrush": {"toothbrush": 6, "tooth brush": 1, "brush": 1, "electric toothbrush": .1},
    "scissors": {"scissors": 6, "pair of scissors": 2, "shears": .3, "scissor": .5, "cutter": .2},
    "toy car": {"toy car": 5, "car": 2, "model car": .6, "toy vehicle": .3, "minicar": .2, "little car": .4,
                "matchbox car": .1, "racing car": .2},
    "teddy bear": {"teddy bear": 4, "teddy": 1.5, "bear": 1.5, "stuffed animal": 1, "plush toy": .5,
                   "stuffed toy": .5, "doll": .3, "plushie": .2},
    "sock": {"sock": 7, "socks": .6, "stocking": .2, "ankle sock": .2, "cotton sock": .2},
    "towel": {"towel": 6, "hand towel": 1, "cloth": 1, "washcloth": .5, "rag": .4, "face towel": .3,
              "dish towel": .3, "napkin": .2},
    "spoon": {"spoon": 7, "teaspoon": 1, "tablespoon": .4, "metal spoon": .3, "ladle": .1, "utensil": .2,
              "silverware": .1},
    "battery": {"battery": 6, "batteries": .3, "cell": .4, "aa battery": .6, "dry cell": .2, "power cell": .1},
}
PLURALS = {"tissues": "packs of tissues", "toothpaste": "toothpaste tubes", "cling film": "rolls of cling film",
           "plastic wrap": "plastic wraps", "saran wrap": "saran wraps", "tape": "tapes", "scissors": "scissors",
           "pair of scissors": "pairs of scissors", "socks": "socks", "batteries": "batteries", "chips": "chips",
           "silverware": "pieces of silverware", "soda": "sodas", "lotion": "lotions", "crisps packet":
           "crisps packets", "shears": "shears", "footwear": "pieces of footwear", "cleaner": "cleaners",
           "duct tape": "rolls of duct tape", "packing tape": "rolls of packing tape", "masking tape":
           "rolls of masking tape", "scotch tape": "rolls of scotch tape", "hand cream": "hand creams",
           "ointment": "ointments", "energy drink": "energy drinks", "teddy": "teddies", "plushie": "plushies"}
MATERIALS: dict[str, tuple[str, ...]] = {
    "can": ("aluminum", "metal"), "bottle": ("plastic",), "box": ("cardboard", "paper"), "tube": ("plastic",),
    "cup": ("ceramic", "plastic"), "ball": ("rubber", "plastic"), "sandal": ("rubber", "plastic"),
    "glove": ("cotton", "rubber", "fabric"), "snack bag": ("plastic", "foil"), "jar": ("glass", "plastic"),
    "tissue box": ("cardboard", "paper"), "spray bottle": ("plastic",), "sponge": ("foam",),
    "plastic wrap": ("plastic",), "tape": ("adhesive",), "marker": ("plastic",), "remote control": ("plastic",),
    "notebook": ("paper",), "toothbrush": ("plastic",), "scissors": ("steel", "metal"), "toy car": ("plastic",),
    "teddy bear": ("fluffy", "soft", "furry"), "sock": ("cotton", "woolen", "fabric"), "towel": ("cotton", "fabric"),
    "spoon": ("metal", "steel"), "battery": ("alkaline",),
}
SHAPE_WORDS: dict[str, dict[str, float]] = {
    "round": {"round": 5, "circular": 1.5, "roundish": .3, "rounded": .4},
    "rectangular": {"rectangular": 4, "square-ish": .3, "boxy": .4, "oblong": .3, "rectangle": .5},
    "square": {"square": 3, "squarish": .3, "cube-shaped": .2},
    "cylindrical": {"cylindrical": 3, "cylinder": .6, "tube-shaped": .3, "round": .5},
    "long": {"long": 5, "elongated": .6, "slender": .4, "stick-like": .2, "longish": .2},
    "thin": {"thin": 4, "skinny": .5, "narrow": .6, "slim": .5},
    "flat": {"flat": 4, "flattened": .3},
}
THING_WORDS = {"thing": 5, "object": 4, "item": 3, "one": 2, "stuff": .2, "piece": .3, "product": .4,
               "goods": .1}
COLOUR_ALIASES: dict[str, dict[str, float]] = {
    "red": {"crimson": .2, "scarlet": .15, "maroon": .1, "reddish": .2, "cherry": .05},
    "blue": {"navy": .2, "azure": .05, "cobalt": .05, "bluish": .1, "royal blue": .1, "dark blue": .3},
    "green": {"emerald": .05, "olive": .05, "greenish": .1, "dark green": .3, "forest green": .05},
    "yellow": {"golden": .1, "mustard": .05, "lemon": .05, "yellowish": .1},
    "white": {"ivory": .05, "cream": .1, "whitish": .1, "snow white": .03},
    "black": {"jet black": .05, "charcoal": .05, "blackish": .05, "dark": .1},
    "orange": {"tangerine": .05, "amber": .05, "orangey": .1, "orangish": .05},
    "pink": {"magenta": .1, "rose": .05, "fuchsia": .05, "pinkish": .1, "hot pink": .1},
    "purple": {"violet": .2, "lavender": .05, "lilac": .05, "plum": .03, "purplish": .1},
    "brown": {"tan": .1, "beige": .1, "chocolate": .05, "brownish": .1, "khaki": .03},
    "grey": {"gray": .3, "ash": .03, "greyish": .1, "slate": .03},
    "silver": {"metallic": .2, "chrome": .05, "steel": .05, "silvery": .1},
}
PATTERN_WORDS: dict[str, dict[str, float]] = {   # before the noun, or "with ..." after it
    "striped": {"striped": 4, "stripy": .5, "pinstriped": .1, "banded": .1},
    "dotted": {"dotted": 3, "polka dot": 1.5, "spotted": 1, "polka-dotted": .3, "speckled": .2},
    "checked": {"checked": 2, "checkered": 2, "plaid": .6, "chequered": .3, "gingham": .1, "tartan": .1},
}
PATTERN_WITH: dict[str, dict[str, float]] = {
    "striped": {"with stripes": 3, "with {c} stripes": 2, "with a striped pattern": .5, "with {c} lines": .3},
    "dotted": {"with dots": 2, "with {c} dots": 2, "with {c} spots": 1, "with polka dots": 1},
    "checked": {"with a checkered pattern": 2, "with {c} checks": 1, "with squares on it": .3,
                "with a check pattern": .5},
}
SIZE_WORDS: dict[str, dict[str, float]] = {
    "small": {"small": 5, "little": 2, "tiny": .8, "mini": .3, "smallish": .2, "petite": .05, "wee": .03},
    "large": {"large": 3, "big": 5, "huge": .5, "giant": .2, "oversized": .1, "bigger": .3, "largish": .1},
}
SHINE_WORDS = {"shiny": 5, "metallic": 2, "glossy": .6, "reflective": .4, "gleaming": .1, "sparkly": .2,
               "polished": .2, "lustrous": .05}
LABEL_PHRASES = {"with a white label": 3, "with a label": 3, "with a sticker": 1, "with writing on it": 1,
                 "with a white sticker": .6, "with text on it": .5, "that has a label": 1, "with a printed label": .3,
                 "with a logo": .3, "with a name tag": .1}
FUNCTION_WORDS: dict[str, dict[str, float]] = {
    "can": {"drink": 1, "beverage": .5}, "bottle": {"drink": 1, "beverage": .5}, "cup": {"drinking": .5},
    "tube": {"toiletry": .3, "cosmetic": .3}, "sponge": {"cleaning": 1, "dishwashing": .3},
    "spray bottle": {"cleaning": 1, "household": .3}, "snack bag": {"food": 1, "junk food": .3},
    "marker": {"writing": 1, "stationery": .4}, "notebook": {"stationery": 1, "writing": .5},
    "toothbrush": {"bathroom": .5, "dental": .3}, "towel": {"bathroom": .5, "kitchen": .3},
    "spoon": {"kitchen": 1, "cutlery": .5}, "teddy bear": {"toy": 1, "kids": .3}, "toy car": {"toy": 1},
    "ball": {"toy": 1, "sports": .3}, "scissors": {"stationery": .5, "cutting": .5},
}
FILLER_BEFORE = {"please": 5, "now": 1, "next": .6, "okay": .4, "ok": .3, "so": .3, "alright": .2, "hey": .1,
                 "first": .2, "then": .2, "kindly": .4, "just": .6, "go ahead and": .4, "i need you to": .5,
                 "i want you to": .4, "i'd like you to": .3, "would you": .6, "can you": 1, "could you": 1.2,
                 "would you please": .3, "could you please": .5, "can you please": .4, "robot": .1,
                 "carefully": .2, "gently": .1, "quickly": .1}
FILLER_AFTER = {"please": 3, "thanks": 1.5, "thank you": 1.5, "for me": .5, "if you can": .2, "right now": .1,
                "when you can": .1, "thank you very much": .2, "cheers": .05, "carefully": .2, "as well": .05,
                "too": .05, "if possible": .1, "asap": .03, "quickly": .1}

# Sentence frames: (with destination, without). {T} target, {D} destination, {to} "to/into", {in} "in/into".
FRAMES: dict[str, tuple[str, str]] = {
    "move": ("move {T} {to} {D}", "move {T}"),
    "move_over": ("move {T} over {to} {D}", "move {T} over"),
    "put": ("put {T} {in} {D}", "put {T} away"),
    "place": ("place {T} {in} {D}", "place {T}"),
    "pick_put": ("pick up {T} and put it {in} {D}", "pick up {T}"),
    "pick_place": ("pick {T} up and place it {in} {D}", "pick {T} up"),
    "take": ("take {T} {to} {D}", "take {T}"),
    "grab_move": ("grab {T} and move it {to} {D}", "grab {T}"),
    "grab_put": ("grab {T} and put it {in} {D}", "grab {T}"),
    "bring": ("bring {T} {to} {D}", "bring {T}"),
    "transfer": ("transfer {T} {to} {D}", "transfer {T}"),
    "relocate": ("relocate {T} {to} {D}", "relocate {T}"),
    "shift": ("shift {T} {to} {D}", "shift {T}"),
    "carry": ("carry {T} {to} {D}", "carry {T} away"),
    "drop": ("drop {T} {in} {D}", "drop {T} somewhere else"),
    "toss": ("toss {T} {in} {D}", "toss {T}"),
    "throw": ("throw {T} {in} {D}", "throw {T} away"),
    "set": ("set {T} {in} {D}", "set {T} aside"),
    "send": ("send {T} {to} {D}", "send {T} away"),
    "deliver": ("deliver {T} {to} {D}", "deliver {T}"),
    "lift_put": ("lift {T} and put it {in} {D}", "lift {T}"),
    "lift_drop": ("lift {T} and drop it {in} {D}", "lift {T} up"),
    "pick_drop": ("pick up {T} and drop it {in} {D}", "pick up {T}"),
    "pick_move": ("pick up {T} and move it {to} {D}", "pick up {T} and move it"),
    "pick_bring": ("pick {T} and bring it {to} {D}", "pick {T}"),
    "get_put": ("get {T} and put it {in} {D}", "get {T}"),
    "fetch": ("fetch {T} and put it {in} {D}", "fetch {T}"),
    "store": ("store {T} {in} {D}", "store {T}"),
    "stash": ("stash {T} {in} {D}", "stash {T}"),
    "deposit": ("deposit {T} {in} {D}", "deposit {T}"),
    "dump": ("dump {T} {in} {D}", "dump {T}"),
    "slide": ("slide {T} over {to} {D}", "slide {T} over"),
    "push": ("push {T} {to} {D}", "push {T} aside"),
    "return": ("return {T} {to} {D}", "return {T}"),
    "want_in": ("i want {T} {in} {D}", "i want {T} moved"),
    "needs_to_go": ("{T} needs to go {to} {D}", "{T} needs to be moved"),
    "should_be": ("{T} should be {in} {D}", "{T} should be moved"),
    "goes": ("{T} goes {in} {D}", "{T} goes elsewhere"),
    "belongs": ("{T} belongs {in} {D}", "{T} belongs somewhere else"),
    "move_it": ("take {T} and move it over {to} {D}", "take {T} and move it"),
    "switch": ("switch {T} {to} {D}", "switch {T}"),
    "put_inside": ("put {T} inside {D}", "put {T} somewhere"),
}
FROM_FRAMES = {"move", "move_over", "take", "grab_move", "bring", "transfer", "relocate", "shift", "carry",
               "send", "deliver", "slide", "push", "return", "switch", "move_it"}

# Destination (and source-bin) phrasings: {V} top/upper/bottom/lower, {H} left/right, {N} a container noun.
# Each keeps the vertical word before the horizontal one, except the "-hand ... at the {V}" forms.
BIN_TEMPLATES: dict[str, float] = {
    "the {V} {H} {N}": 10, "the {N} at the {V} {H}": 2, "the {N} in the {V} {H}": 1, "the {N} on the {V} {H}": 1,
    "the {V}-{H} {N}": 1.5, "the {V} {H} one": .6, "the {V} {H}": .8, "{V} {H} {N}": .8, "{V} {H}": .3,
    "the {N} in the {V} {H} corner": .4, "the {N} located at the {V} {H}": .2, "the {N} to the {V} {H}": .2,
    "the {V} {H}-hand {N}": .4, "the {V} {H} hand {N}": .2, "the {N} that is {V} {H}": .15,
    "the {N} on the {V} {H} side": .3, "the {V} {H} side {N}": .2, "the {N} at {V} {H}": .3,
    "the {V}most {H} {N}": .1, "the {N} which is at the {V} {H}": .1,
}
CORNER_TEMPLATES: dict[str, float] = {"the {V} {H} corner": 3, "the {V}-{H} corner": .5,
                                      "the {V} {H} corner {N}": .4, "the corner {N} at the {V} {H}": .2}
CONTAINER_NOUNS: dict[str, float] = {"box": 10, "bin": 5, "container": 3, "basket": .6, "tray": .6, "crate": .4,
                                     "tub": .3, "bucket": .3, "compartment": .3, "section": .4, "area": .4,
                                     "spot": .2, "space": .2, "quadrant": .15, "square": .1, "case": .1,
                                     "holder": .05, "cubby": .05}


def destination_phrasings() -> int:
    """How many distinct destination phrasings the lexicon can produce (template x container noun)."""
    forms = set()
    for tpl in list(BIN_TEMPLATES) + list(CORNER_TEMPLATES):
        for noun in CONTAINER_NOUNS:
            forms.add(tpl.format(V="V", H="H", N=noun))
    return len(forms)
