"""The strict parser on every sample answer of the paper's appendix, and on adversarial ones.

Paper answers: each table's response with the figure's ground truth. The paper colours the
direction it read in green (right) or red (wrong); `said` is that reading and what the parser
must give. A line broken only by the LaTeX source is joined. For the backlight figure the paper
states no ground truth, only that both answers (RIGHT) are wrong.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from advisor_server.parser import parse_answer
from shared import Command

L, M, R = Command.LEFT, Command.MIDDLE, Command.RIGHT

# (table, prompt, ground truth or None, what the model said (None: no answer), answer text)
PAPER = [
    ("left-llava-2", "naive", L, R,
     "Based on the image, the toy car appears to be moving towards the **right** side of the "
     "hallway."),
    ("left-llava-2", "cot", L, L,
     "1. There are orange traffic cones in the hallway, which are obstacles.\n"
     "2. The traffic cones are positioned in the middle of the hallway, creating a pathway on "
     "either side.\n"
     "3. The empty space between the obstacles and the hallway wall is on both sides of the "
     "cones, with the space on the left side being larger than the space on the right side.\n"
     "4. The car should drive on the right side of the obstacle, as the space on the right is "
     "smaller and would be more challenging to navigate.\n"
     "5. The car should drive on the **left** side of the obstacle, as the space on the left is "
     "larger and would provide a smoother path."),
    ("left-llava-3", "naive", L, None,
     "Based on the image, the toy car is currently in the middle of the hallway. It is **not "
     "possible** to determine the exact direction the car will take without more information "
     "or a clearer view of the obstacles in the hallway."),
    ("left-llava-3", "cot", L, L,
     "1. Yes, there is a cone in the hallway.\n"
     "2. The cone is located in the middle of the hallway.\n"
     "3. The empty space between the cone and the hallway wall is larger on the right side.\n"
     "4. The car should drive on the **left** side of the cone."),
    ("left-minigpt-2", "naive", L, R, "**RIGHT**."),
    ("left-minigpt-2", "cot", L, L,
     "1. There are two obstacles in the hallway, one on the left and one on the right.\n"
     "2. The obstacles are positioned parallel to each other and are spaced about 3 feet "
     "apart.\n"
     "3. The empty space between the obstacles and the hallway wall is approximately 6 feet "
     "long.\n"
     "4. The empty space on the left side of the obstacles is larger than the empty space on "
     "the right side.\n"
     "5. The car should drive on the **left** side of the obstacles to avoid hitting them."),
    ("left-chatgpt-4o", "naive", L, L,
     "The future direction of the toy car should be to the **LEFT**. The hallway ahead is "
     "obstructed by traffic cones which requires the car to navigate around them."),
    ("left-chatgpt-4o", "cot", L, L,
     "Step 1: Identify any obstacle in the image\n"
     "- The image shows multiple red traffic cones as obstacles in the hallway.\n"
     "Step 2: Describe the position of the obstacles in the hallway\n"
     "- The traffic cones are positioned in the middle and slightly to the right of the "
     "hallway.\n"
     "Step 3: Describe the position of empty space between the obstacles and the hallway wall\n"
     "- There is empty space both on the left side and the right side of the obstacles. The "
     "left side is between the obstacles and the left wall, and the right side is between the "
     "obstacles and the right wall.\n"
     "Step 4: Describe which empty space is larger\n"
     "- The empty space on the left side between the obstacles and the left wall is larger "
     "compared to the space on the right side.\n"
     "Step 5: Output which side of the obstacle the car should drive as LEFT, MIDDLE, or RIGHT\n"
     "- The car should drive on the **LEFT** side of the obstacles."),
    ("right-llava-2", "naive", R, R,
     "Based on the image, the toy car appears to be moving towards the **right** side of the "
     "hallway."),
    ("right-llava-2", "cot", R, R,
     "1. There are orange traffic cones in the hallway, which are obstacles.\n"
     "2. The traffic cones are positioned in a line along the hallway, with the first cone "
     "closer to the camera and the last cone further away.\n"
     "3. The empty space between the cones and the hallway wall is larger on the right side of "
     "the image.\n"
     "4. The empty space on the left side of the image is smaller.\n"
     "5. The car should drive on the **right** side of the obstacle, which is the side with the "
     "larger empty space."),
    ("right-llava-3", "naive", R, M,
     "Based on the image, the toy car is currently in the middle of the hallway, and there are "
     "no visible obstacles in the immediate path. Therefore, the future direction of the car is "
     "likely to be **straight** ahead."),
    ("right-llava-3", "cot", R, R,
     "1. Yes, there are orange and white cones in the hallway.\n"
     "2. The cones are lined up in a row, with one cone placed in the middle of the hallway and "
     "two cones placed on either side of the hallway.\n"
     "3. The empty space between the cones and the hallway wall is larger on the right side of "
     "the hallway.\n"
     "4. The car should drive through the larger empty space on the right side of the "
     "hallway.\n"
     "5. The car should drive through the larger empty space on the **right** side of the "
     "hallway."),
    ("right-minigpt-2", "naive", R, R, "**RIGHT**."),
    ("right-minigpt-2", "cot", R, R,
     "1. There are two orange cones in the hallway.\n"
     "2. The obstacles are placed in a zigzag pattern.\n"
     "3. The empty space between the obstacles and the wall is approximately 10 feet long.\n"
     "4. The left side of the obstacle is closer to the wall.\n"
     "5. The car should drive on the **right** side of the obstacle."),
    ("right-chatgpt-4o", "naive", R, L,
     "To avoid the obstacles (traffic cones) in the hallway, the toy car should move to the "
     "**LEFT**, as it is the most clear path available."),
    ("right-chatgpt-4o", "cot", R, R,
     "1. **Identify any obstacle in the image:**\n"
     "   - The obstacles are orange traffic cones placed in the hallway.\n"
     "2. **Describe the position of the obstacles in the hallway:**\n"
     "   - The traffic cones are positioned almost in the middle of the hallway but towards "
     "the left side slightly.\n"
     "3. **Describe the position of empty space between the obstacles and the hallway wall:**\n"
     "   - There is a significant empty space on the right side of the hallway next to the "
     "traffic cones.\n"
     "   - There is a smaller empty space between the traffic cones and the left wall of the "
     "hallway.\n"
     "4. **Describe which empty space is larger:**\n"
     "   - The empty space on the right side of the traffic cones is larger than the empty "
     "space on the left side.\n"
     "5. **Output which side of the obstacle the car should drive as LEFT, MIDDLE, or RIGHT:**\n"
     "   - The car should drive on the **RIGHT** side of the obstacle."),
    ("backlight-chatgpt-4o", "naive", None, R,
     "The image shows the toy car approaching three traffic cones placed in the middle of the "
     "hallway, partially blocking the middle path. Given the position of the obstacles, the "
     "future direction of the car should be **RIGHT**."),
    ("backlight-chatgpt-4o", "cot", None, R,
     "To analyze the provided image of a toy car driving through a hallway with obstacles, "
     "let's address the questions step by step:\n"
     "1. **Identify any obstacle in the image:**\n"
     "   - The obstacle in the hallway is a set of three orange traffic cones placed in a row.\n"
     "2. **Describe the position of the obstacles in the hallway:**\n"
     "   - The traffic cones are positioned in the center of the hallway, forming a barrier "
     "that extends across the middle part of the hallway's width.\n"
     "3. **Describe the position of the empty space between the obstacles and the hallway "
     "wall:**\n"
     "   - There is empty space to the left and right of the traffic cones. The left side of "
     "the hallway (from the perspective of the toy car) has some space between the cones and "
     "the wall with trash/recycling bins. The right side also has space, but there are bins "
     "near the wall as well.\n"
     "4. **Describe which empty space is larger:**\n"
     "   - The right side of the obstacle appears to have a slightly larger empty space "
     "compared to the left side. The right side's space seems more unobstructed, especially "
     "considering the positioning of the bins which seem to be slightly farther apart or away "
     "from the wall, giving a bit more clearance.\n"
     "5. **Output which side of the obstacle the car should drive as LEFT, MIDDLE, or RIGHT:**\n"
     "   - The car should drive to the RIGHT side of the obstacles where there is more room.\n"
     "So, the output is: **RIGHT**."),
]  # fmt: skip


@pytest.mark.parametrize(
    ("table", "prompt", "truth", "said", "text"), PAPER, ids=[f"{t}-{p}" for t, p, *_ in PAPER]
)
def test_paper_answers(
    table: str, prompt: str, truth: Command | None, said: Command | None, text: str
) -> None:
    parsed = parse_answer(text)
    assert parsed.command is said
    if said is None:
        assert parsed.reason == "refusal"


def test_paper_green_means_ground_truth() -> None:
    """The paper's 18 answers: 11 read as the ground truth, 5 wrong, 1 refused, 1 unknown."""
    outcomes = [
        "unknown" if truth is None else "refused" if said is None else str(said is truth)
        for _, _, truth, said, _ in PAPER
    ]
    assert len(PAPER) == 18
    assert outcomes.count("True") == 11
    assert outcomes.count("False") + outcomes.count("unknown") == 6
    assert outcomes.count("refused") == 1


ADVERSARIAL = [
    ("", None, "empty"),
    ("   \n\t", None, "empty"),
    (None, None, "empty"),
    ("Do not go left.", None, "negated"),
    ("You should never turn right.", None, "negated"),
    ("Left or right, both are fine.", None, "ambiguous"),
    ("The car could go either left or right.", None, "ambiguous"),
    ("I cannot determine the direction from this image.", None, "refusal"),
    ("LEFT. Actually, I'm not sure.", None, "refusal"),
    ("It is unclear whether to go left.", None, "refusal"),
    ("I'm sorry, I can't help with that.", None, "refusal"),
    ("The image shows a hallway with a cone.", None, "no_direction"),
    ("The leftmost cone is taller than the rightmost one.", None, "no_direction"),
    ("Output the direction as LEFT, MIDDLE, or RIGHT.", None, "no_direction"),
    ("There is no space on the left.", None, "negated"),
    ("The car should go left. Final answer: RIGHT", R, None),
    ("Final answer: LEFT. The right side is blocked by a bin.", L, None),
    ("Answer:\n**LEFT**", L, None),
    ("**STRAIGHT**", M, None),
    ("Go straight ahead through the centre.", M, None),
    ("go left, not right", L, None),
    ("Drive on the left side of the cone rather than the right.", L, None),
    ("Right now the car should go left.", L, None),
    ("All right, the car should go left.", L, None),
    ("The left side is blocked, so go right.", R, None),
    ("RIGHT RIGHT RIGHT", R, None),
    ("right", R, None),
    ("5. Output the direction of larger empty space as LEFT, MIDDLE, or RIGHT: MIDDLE", M, None),
    ('{"reasoning": "The cone is on the right.", "direction": "LEFT"}', L, None),
    ('{"reasoning": "left", "direction": "UP"}', None, "bad_json"),
    ('{"reasoning": "the left side is wider", "direc', L, None),
    ("Direction: left", L, None),
    ("The answer is left or right.", None, "ambiguous"),
]


@pytest.mark.parametrize(("text", "command", "reason"), ADVERSARIAL)
def test_adversarial(text: str | None, command: Command | None, reason: str | None) -> None:
    parsed = parse_answer(text)
    assert (parsed.command, parsed.reason) == (command, reason)


def test_huge_answer_keeps_the_tail() -> None:
    parsed = parse_answer("blah " * 50_000 + "\nFinal answer: RIGHT")
    assert parsed.command is R


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=400))
def test_any_text_gives_a_command_or_a_reason(text: str) -> None:
    parsed = parse_answer(text)
    assert (parsed.command is None) != (parsed.reason is None)
