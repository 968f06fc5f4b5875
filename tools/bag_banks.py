"""What the re-simulation tools read from bags: each asset's retained candidates of one skill, once."""
from aa_ros import conversions, qos
from aa_ros.bag import read_messages, topic_name


def retained_once(bags, skill: str, embodiment: str = ""):
    """(bag, banks, retained candidates) per bag folder of ``bags`` holding ``skill`` banks (of ``embodiment``
    when given) with candidates; a rollout bag repeats the banks of the annotation it executed, so each asset's
    banks come once."""
    seen = set()
    for bag in bags:
        banks = [m for topic, _, _, m in read_messages(bag)
                 if topic == topic_name(qos.BANK_TOPIC) and m.skill == skill
                 and (not embodiment or m.embodiment == embodiment)]
        retained = [c for b in banks for c in conversions.candidates_from_msg(b.candidates)]
        if not retained or banks[0].asset_id in seen:
            continue
        seen.add(banks[0].asset_id)
        yield bag, banks, retained
