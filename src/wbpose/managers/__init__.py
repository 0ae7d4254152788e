"""Managers of a manager-based environment (Isaac Lab's split), one file each."""

from wbpose.managers.action import ActionManager
from wbpose.managers.command import CommandManager, CommandTerm
from wbpose.managers.curriculum import CurriculumManager, RewardWeightRamp
from wbpose.managers.event import EventManager
from wbpose.managers.observation import ObservationManager
from wbpose.managers.reward import RewardManager
from wbpose.managers.termination import TerminationManager
from wbpose.managers.terms import (
    CommandTermCfg,
    CurriculumTermCfg,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    ObservationTermCfg,
    RewardTermCfg,
    TermCfg,
    TerminationTermCfg,
)

__all__ = [
    "ActionManager", "CommandManager", "CommandTerm", "CommandTermCfg", "CurriculumManager", "CurriculumTermCfg",
    "EventManager", "EventTermCfg", "JointPositionActionCfg", "ObservationGroupCfg", "ObservationManager",
    "ObservationTermCfg", "RewardManager", "RewardTermCfg", "RewardWeightRamp", "TermCfg", "TerminationManager",
    "TerminationTermCfg",
]
