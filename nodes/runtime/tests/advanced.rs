//! Advanced streams over a real router on loopback: samples published while the router was
//! down come back from the publisher's cache, in order; a keeper answers for a publisher that
//! died, without sending anything anyone subscribed to.

use std::time::{Duration, Instant};

use omni_protocol::{Pose2, PoseEstimate, Twist2};
use omni_runtime::{Delivery, History, Node};

mod common;
use common::{client, free_port, router};

fn pose(x: f64) -> PoseEstimate {
    PoseEstimate::new(Pose2::new(x, 0.0, 0.0), Twist2::ZERO)
}

async fn next_sample(sub: &mut omni_runtime::AdvancedSubscriber<PoseEstimate>) -> PoseEstimate {
    match tokio::time::timeout(Duration::from_secs(10), sub.recv()).await {
        Ok(Some(Delivery::Sample(r))) => r.msg,
        Ok(Some(Delivery::Missed(m))) => panic!("missed {m:?}"),
        other => panic!("no sample: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn what_was_published_while_the_router_was_down_is_recovered_in_order() {
    let port = free_port();
    let r = router(port).await;
    let a = Node::start("a", &client(port, "adv1")).await.unwrap();
    let b = Node::start("b", &client(port, "adv1")).await.unwrap();
    let poses = a.advanced_publisher::<PoseEstimate>().await.unwrap();
    assert!(poses.is_advanced());
    let mut sub = b.advanced_subscriber::<PoseEstimate>(History::None).await.unwrap();
    assert!(poses.wait_for_subscriber(Duration::from_secs(10)).await);
    for i in 0..5 {
        poses.put(pose(f64::from(i))).await.unwrap();
    }
    for i in 0..5 {
        assert_eq!(next_sample(&mut sub).await.header.seq, i);
    }
    // The router goes away; 50 samples go nowhere.
    r.close().await.unwrap();
    for i in 5..55 {
        poses.put(pose(f64::from(i))).await.unwrap();
    }
    let r = router(port).await;
    // The next sample, once routes are back, shows the gap; the cache fills it.
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut i = 55;
    let mut got = Vec::new();
    while got.len() < 51 {
        assert!(Instant::now() < deadline, "recovered {} of 51", got.len());
        poses.put(pose(f64::from(i))).await.unwrap();
        i += 1;
        while let Some(d) = sub.try_recv() {
            match d {
                Delivery::Sample(s) => got.push(s.msg.header.seq),
                Delivery::Missed(m) => panic!("missed {m:?}"),
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let want: Vec<u64> = (5..5 + got.len() as u64).collect();
    assert_eq!(got, want, "every sample, in order");
    assert_eq!(sub.stats().missed(), 0);
    a.close("test").await;
    b.close("test").await;
    r.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_keeper_answers_for_a_dead_publisher_and_sends_nothing() {
    let port = free_port();
    let r = router(port).await;
    let estimator = Node::start("estimator", &client(port, "adv2")).await.unwrap();
    let wheels = Node::start("wheels", &client(port, "adv2")).await.unwrap();
    let watcher = Node::start("watch", &client(port, "adv2")).await.unwrap();
    let _keeper = wheels.keeper::<PoseEstimate>().await.unwrap();
    let mut plain = watcher.subscriber::<PoseEstimate>().await.unwrap();
    let poses = estimator.advanced_publisher::<PoseEstimate>().await.unwrap();
    assert!(poses.wait_for_subscriber(Duration::from_secs(10)).await);
    for i in 0..3u32 {
        poses.put_stamped(pose(f64::from(i)), 1_000 + u64::from(i)).await.unwrap();
    }
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while seen.len() < 3 {
        assert!(Instant::now() < deadline, "saw {seen:?}");
        if let Some(p) = plain.try_recv() {
            seen.push(p.msg.pose.x);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The estimator dies (its own cache with it); a new one asks.
    drop(poses);
    estimator.close("killed").await;
    let again = Node::start("estimator", &client(port, "adv2")).await.unwrap();
    let last = again.last_cached::<PoseEstimate>(Duration::from_secs(5)).await.unwrap();
    let last = last.expect("the keeper answers").msg;
    assert_eq!((last.pose.x, last.header.stamp_ns), (2.0, 1_002), "the newest, as published");
    // Nobody got the keeper's copies.
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(plain.try_recv().is_none(), "the keeper sent a copy");
    assert_eq!(seen, [0.0, 1.0, 2.0]);
    // Nothing cached anywhere: None at the deadline.
    let other = Node::start("x", &client(port, "adv3")).await.unwrap();
    let t = Instant::now();
    assert!(other.last_cached::<PoseEstimate>(Duration::from_millis(300)).await.unwrap().is_none());
    assert!(t.elapsed() < Duration::from_secs(3));
    for n in [again, wheels, watcher, other] {
        n.close("test").await;
    }
    r.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn what_the_cache_no_longer_holds_is_one_miss_event_with_its_count() {
    let port = free_port();
    let r = router(port).await;
    let a = Node::start("a", &client(port, "adv4")).await.unwrap();
    let b = Node::start("b", &client(port, "adv4")).await.unwrap();
    let poses = a.advanced_publisher::<PoseEstimate>().await.unwrap();
    let mut sub = b.advanced_subscriber::<PoseEstimate>(History::None).await.unwrap();
    assert!(poses.wait_for_subscriber(Duration::from_secs(10)).await);
    poses.put(pose(0.0)).await.unwrap();
    assert_eq!(next_sample(&mut sub).await.header.seq, 0);
    let depth = omni_runtime::Recovery::of(omni_protocol::Topic::StatePose).unwrap();
    let depth = depth.cache_samples() as u64;
    // 100 more than the cache holds go nowhere.
    r.close().await.unwrap();
    for i in 1..=depth + 100 {
        poses.put(pose(i as f64)).await.unwrap();
    }
    let r = router(port).await;
    let deadline = Instant::now() + Duration::from_secs(15);
    let (mut missed, mut got) = (Vec::new(), Vec::new());
    let mut i = depth + 101;
    while got.last().is_none_or(|&s| s < depth + 101) {
        assert!(Instant::now() < deadline, "missed {missed:?}, got {} samples", got.len());
        poses.put(pose(i as f64)).await.unwrap();
        i += 1;
        while let Some(d) = sub.try_recv() {
            match d {
                Delivery::Sample(s) => got.push(s.msg.header.seq),
                Delivery::Missed(m) => missed.push((m.count, got.len())),
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(missed.len(), 1, "{missed:?}");
    // The 100 oldest (one or two more if the cache moved on before it was asked), reported
    // before what was recovered, then what the cache still held: every sample accounted for.
    let (count, before) = (u64::from(missed[0].0), missed[0].1);
    assert!((100..=103).contains(&count) && before == 0, "{missed:?}");
    assert_eq!(sub.stats().missed(), count);
    assert_eq!(got[0], 1 + count, "then the cache's {depth}, in order");
    assert!(got.windows(2).all(|w| w[1] == w[0] + 1), "in order");
    a.close("test").await;
    b.close("test").await;
    r.close().await.unwrap();
}
