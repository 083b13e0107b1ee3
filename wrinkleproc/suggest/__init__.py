"""Suggested wrinkle strokes from the photo (``wrinkleproc suggest``), method.md §9.

The paper lets the wrinkle lines come from a detector instead of the operator's hand.
This stage proposes strokes with classical, offline filters; the operator accepts, edits
or discards them (annotation page layer, or ``--write``).  docs/suggest.md describes the
method and its measured limits.

Passes, in the order data flows (small pure functions over arrays; typed records between):

1. :mod:`.face` — the face's points and contours (:class:`FaceOutline`) from the operator's
   landmarks or the 468-point face mesh; :mod:`.regions` — regions bounded by them;
2. :mod:`.skin` — the cheeks' colour: off-colour pixels (hair, brows) leave the forehead;
3. :mod:`.valley` — the multi-scale valley filter (:class:`ValleyMaps`);
4. :mod:`.candidates` — candidate lines per region (:class:`Candidate`);
5. :mod:`.cues` — hair and skin texture are not wrinkles;
6. :mod:`.merge` — one groove, one suggestion, on its centre;
7. :mod:`.params` — width, depth, A, B, confidence (:class:`Estimate`);
8. :mod:`.detect` — :func:`suggest_strokes` runs them; :mod:`.draw`, :mod:`.customer` and
   :mod:`.cli` are the edges (image, folder, command).
"""

from wrinkleproc.suggest.cli import add_arguments, run
from wrinkleproc.suggest.customer import (
                                          BACKUP_DIR,
                                          STROKES,
                                          SUGGESTED,
                                          merge_suggestions,
                                          suggest_customer,
                                          write_accepted,
)
from wrinkleproc.suggest.detect import SuggestResult, suggest_config, suggest_strokes
from wrinkleproc.suggest.draw import suggestions_png
from wrinkleproc.suggest.face import (
                                          FaceOutline,
                                          outline_from_face_mesh,
                                          outline_from_landmarks,
                                          outline_from_points,
)
from wrinkleproc.suggest.params import daf_profile, fit_ab
from wrinkleproc.suggest.regions import Region, face_regions
from wrinkleproc.suggest.valley import ValleyMaps, valley_response

__all__ = [
                                          "BACKUP_DIR",
                                          "STROKES",
                                          "SUGGESTED",
                                          "FaceOutline",
                                          "Region",
                                          "SuggestResult",
                                          "ValleyMaps",
                                          "add_arguments",
                                          "daf_profile",
                                          "face_regions",
                                          "fit_ab",
                                          "merge_suggestions",
                                          "outline_from_face_mesh",
                                          "outline_from_landmarks",
                                          "outline_from_points",
                                          "run",
                                          "suggest_config",
                                          "suggest_customer",
                                          "suggest_strokes",
                                          "suggestions_png",
                                          "valley_response",
                                          "write_accepted",
]
